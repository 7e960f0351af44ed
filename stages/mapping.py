"""Joint-set mapping stages: a clip record on one skeleton -> the same clip on another, through a
mapping the sources define (``schemas.skeletons.get_mapping``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline import Input, stage
from schemas.clip import CLIP_SCHEMA, ClipRecord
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


@dataclass(frozen=True)
class MapParams:
    target: str = "t2m22"


@stage(name="humanact12_mapped", version="1", inputs={"clip": Input("humanact12_clip")}, params=MapParams,
       output=CLIP_SCHEMA)
def humanact12_mapped(clip: dict, params: MapParams) -> dict:
    """HumanAct12 (SMPL-24) clips on another skeleton (default the HumanML3D t2m-22)."""
    return map_clip(ClipRecord.from_record(clip), params.target).validate().to_record()


@stage(name="h36m17", version="1", inputs={"clip": Input("h36m_expmap_clip")}, output=CLIP_SCHEMA)
def h36m17(clip: dict) -> dict:
    """Human3.6M exp-map clips on the common 17-joint subset (VideoPose3D order)."""
    return map_clip(ClipRecord.from_record(clip), "h36m17").validate().to_record()


@stage(name="h36m_ltd22", version="1", inputs={"clip": Input("h36m_expmap_clip")}, output=CLIP_SCHEMA)
def h36m_ltd22(clip: dict) -> dict:
    """Human3.6M exp-map clips on LTD's 22 joints (the 3D motion-prediction protocol)."""
    return map_clip(ClipRecord.from_record(clip), "h36m_ltd22").validate().to_record()
