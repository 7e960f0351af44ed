"""``motionpipe export dsag-h5``: the ``*_xpose_dsag`` outputs as DSAG's training h5.

Keys as DSAG's ``pose.py`` reads them (models_dsag_umcvae.md §2.1): ``x`` (N,T,2,52,3), ``pose``
(N,T,2,52,3,3), ``mean_pose`` (N,2,52,3), ``y`` (N,), ``root`` (N,T,2,1,3), plus ``mask``
(N,T,2), ``length_code`` (N,T,1), ``wrists`` (N,T,12), ``root_residual`` (N,T,6) and ``file_name``
(N,) bytes; test-split samples under the same keys prefixed ``test_`` (the layout of the release's
``NTU-X-Global-2-Persons.h5``). File attributes record the label space, the 6D convention and the
frame. Samples in sorted clip order; no timestamps (``track_times=False``), so the same outputs
give the same bytes.

``y`` is in the DAG's ``label_space``; the defaults (``ntu1``, HumanAct12 ``coarse1``) are 1-based
because ``pose.py`` subtracts 1 before indexing its class names. A 0-based space is written as asked,
with a warning (:func:`dsag_label_warning`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

KEYS = ("x", "pose", "mean_pose", "root", "mask", "length_code", "wrists", "root_residual")


def _stack(records: list[dict[str, Any]], prefix: str, out: dict[str, np.ndarray], template: dict[str, Any]) -> None:
    """Stack one split; an empty split keeps the other split's trailing shapes (0, T, ...)."""
    for key in KEYS:
        out[prefix + key] = (np.stack([r[key] for r in records]) if records else
                             np.zeros((0, *template[key].shape), template[key].dtype))
    out[prefix + "y"] = np.array([int(r["meta"]["label"]) for r in records], np.int64)
    out[prefix + "file_name"] = np.array([r["meta"]["sample"].encode() for r in records], dtype="S")


def write_dsag_h5(path: Path, outputs: Mapping[str, dict[str, Any]], overwrite: bool = False) -> dict[str, Any]:
    """Write every sample of ``outputs`` (clip id -> ``xpose_dsag`` record) to ``path`` atomically."""
    import h5py

    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists (pass --overwrite to replace it)")
    if not outputs:
        raise ValueError("no DSAG-layout outputs in this workspace: run the ntu_xpose or humanact12_xpose DAG first")
    records = [outputs[c] for c in sorted(outputs)]
    train = [r for r in records if r["meta"]["split"] != "test"]
    test = [r for r in records if r["meta"]["split"] == "test"]
    arrays: dict[str, np.ndarray] = {}
    _stack(train, "", arrays, records[0])
    _stack(test, "test_", arrays, records[0])
    spaces = sorted({json.dumps(r["meta"]["label_space"], sort_keys=True) for r in records})
    if len(spaces) != 1:
        raise ValueError(f"samples use {len(spaces)} label spaces; export one DAG at a time: {spaces}")
    attrs = {"label_space": spaces[0], "rot6d": "interleaved_columns (DSAG rotmat_to_rot6d)",
             "frame": records[0]["meta"]["frame"], "joints": "dsag52", "created_by": "motionpipe export dsag-h5"}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with h5py.File(tmp, "w", libver=("v110", "v110"), track_order=True) as f:
        for key in sorted(arrays):
            f.create_dataset(key, data=arrays[key], track_times=False)
        for key in sorted(attrs):
            f.attrs[key] = attrs[key]
    os.replace(tmp, path)
    return {"train": len(train), "test": len(test), "keys": len(arrays), "path": str(path),
            "warning": dsag_label_warning(json.loads(spaces[0]))}


def dsag_label_warning(label_space: dict[str, Any]) -> str | None:
    """Why DSAG's released ``pose.py`` would misread ``y`` in ``label_space`` (it subtracts 1), or None."""
    from stages.xpose.selection import first_class_id

    space = label_space.get("space")
    if first_class_id(space) == 1:
        return None
    stage = "ntu_xpose_sequence" if label_space.get("dataset", "ntu") == "ntu" else "ha12_xpose_sequence"
    default = "ntu1" if stage == "ntu_xpose_sequence" else "coarse1"
    return (f"y is 0-based (label space {space!r}); DSAG's released pose.py subtracts 1 from y, so it would "
            f"read every class one lower (class 0 as -1); for it, set [params.{stage}] label_space = {default!r}")


def dsag_outputs(ws: Any, dag: str) -> Mapping[str, dict[str, Any]]:
    """The ``<prefix>_xpose_dsag`` outputs of a workspace for ``dag`` (ntu_xpose or humanact12_xpose)."""
    prefix = {"ntu_xpose": "ntu", "humanact12_xpose": "ha12"}.get(dag)
    if prefix is None:
        raise ValueError(f"export dsag-h5: --dag must be ntu_xpose or humanact12_xpose, not {dag!r}")
    return ws.read_outputs(f"{prefix}_xpose_dsag")
