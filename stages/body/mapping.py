"""Joint-set mapping: a clip record on one skeleton -> the same clip on another, through a mapping
the sources define (``schemas.skeletons.get_mapping``)."""

from __future__ import annotations

import numpy as np

from schemas.clip import ClipRecord
from schemas.skeletons import get_mapping, get_skeleton


def map_clip(record: ClipRecord, target: str) -> ClipRecord:
    """Select/reorder joints (and per-joint channels). Local rotations on the clip's own skeleton
    are kept only when the target tree is the source tree restricted to the kept joints (e.g.
    SMPL-24 -> t2m-22); rotations on a separate ``rotation_skeleton`` are kept as they are."""
    mapping = get_mapping(record.skeleton, target)
    source, dest = get_skeleton(record.skeleton), get_skeleton(target)
    idx = list(mapping.indices)
    same_tree = (source.parents is not None and dest.parents is not None and idx == list(range(len(idx)))
                 and tuple(dest.parents) == tuple(source.parents[: len(idx)]))
    notes = list(record.provenance.get("notes", [])) if isinstance(record.provenance.get("notes"), list) \
        else ([record.provenance["notes"]] if record.provenance.get("notes") else [])
    separate = record.rotation_skeleton is not None
    keep = same_tree or separate
    notes.append(f"joints mapped {record.skeleton} -> {target}" + ("" if keep or record.rotations is None
                                                                     else "; rotations dropped (different tree)"))
    return ClipRecord(
        clip_id=record.clip_id, source=record.source, fps=record.fps, skeleton=target,
        joints=np.ascontiguousarray(record.joints[:, :, idx]), valid=record.valid, frame=record.frame,
        source_meta=record.source_meta, labels=record.labels, captions=record.captions,
        provenance={**record.provenance, "notes": notes},
        rotations=(record.rotations if separate else np.ascontiguousarray(record.rotations[:, :, idx]))
        if keep and record.rotations is not None else None,
        rotation_skeleton=record.rotation_skeleton,
        root=record.root, channels={k: np.ascontiguousarray(v[:, :, idx]) if v.ndim == 4 else v for k, v in record.channels.items()})
