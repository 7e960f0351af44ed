"""Which NTU samples an Xpose dataset keeps, their labels, split, and the crop/pad to the model length.

Class lists (NTU action ids, 1-based; models_dsag_umcvae.md §1.1, §8 item 5):

* ``released94``: the released DSAG ``select_classes``, NTU 1-49 and 61-105. It drops **all** 26
  two-person classes, not only the contact ones [V].
* ``no_contact``: the paper's wording, "omits two-person contact classes" [P]: every class but
  :data:`CONTACT_CLASSES`. That list is ours [I]: the mutual classes whose names (NTU README) say
  the two bodies touch, directly or by handing an object over.
* ``all``: the 120 classes.

Label spaces of ``y`` (``label_space``), each for the reader that uses it as it is:

* ``ntu1`` (default): the NTU action id, 1-based. DSAG's released ``pose.py`` subtracts 1 and
  indexes its 120 NTU class names (models_dsag_umcvae.md §2.1), so this is the space it trains on.
* ``position0``: the index in the class list (0..93 for ``released94``), what the release's step 1
  writes; for a reader that uses ``y`` as a 0-based index into that list (a 94-class model).
* ``ntu0``: the NTU id minus 1; for a reader that uses ``y`` as a 0-based index into the 120 classes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

NTU_CLASSES = tuple(range(1, 121))
RELEASED_94 = tuple(range(1, 50)) + tuple(range(61, 106))
# Body contact: punch/slap, kick, push, pat on back, hug, touch pocket, handshake, hit with object,
# knock over, grab stuff, step on foot, high-five, support with one's hand; object handed over:
# giving something, cheers and drink, carry together, exchange things [I].
CONTACT_CLASSES = (50, 51, 52, 53, 55, 56, 57, 58, 106, 108, 109, 111, 112, 113, 114, 118, 119)
CLASS_LISTS: dict[str, tuple[int, ...]] = {
    "released94": RELEASED_94,
    "no_contact": tuple(a for a in NTU_CLASSES if a not in CONTACT_CLASSES),
    "all": NTU_CLASSES,
}
FRONT_VIEWS = ("C003R001", "C002R002")  # released "front facing samples" (camera, replication) [V]


def view_of(name: str) -> str:
    """``S001C003P001R001A001`` -> ``C003R001``."""
    from stages.readers.ntu_naming import parse_ntu_name

    n = parse_ntu_name(name)
    return f"C{n.camera:03d}R{n.replication:03d}"


def keep_reason(name: str, classes: str, views: list[str] | tuple[str, ...]) -> str | None:
    """None when the sample is kept, else why not (class or view)."""
    from stages.readers.ntu_naming import parse_ntu_name

    n = parse_ntu_name(name)
    if classes not in CLASS_LISTS:
        raise ValueError(f"unknown class list {classes!r} (known: {', '.join(CLASS_LISTS)})")
    if n.action not in CLASS_LISTS[classes]:
        return f"class A{n.action:03d} is not in the {classes} list"
    if views and view_of(name) not in views:
        return f"view {view_of(name)} is not one of {', '.join(views)}"
    return None


NTU_LABEL_SPACES = ("ntu1", "position0", "ntu0")
HUMANACT12_LABEL_SPACES = ("coarse1", "coarse0", "fine1", "fine0")
ONE_BASED_SPACES = frozenset({"ntu1", "coarse1", "fine1"})
_ZERO_BASED = {"ntu1": "ntu0", "coarse1": "coarse0", "fine1": "fine0"}


def first_class_id(space: str | None) -> int:
    """The ``y`` of a space's first class: 1 for the 1-based spaces (``ntu1``, ``coarse1``,
    ``fine1``), else 0. ``y - first_class_id(space)`` is the 0-based class index."""
    return 1 if space in ONE_BASED_SPACES else 0


def zero_based_space(space: str) -> str:
    """The 0-based space that counts the same classes (``ntu1`` -> ``ntu0``; 0-based ones unchanged)."""
    return _ZERO_BASED.get(space, space)


def label_of(action: int, classes: str, space: str) -> int:
    """``ntu1``: the NTU id (1-based, what DSAG's ``pose.py`` reads); ``position0``: index in the
    class list (the release's step-1 0..93); ``ntu0``: the NTU id minus 1."""
    if space == "position0":
        return CLASS_LISTS[classes].index(action)
    if space == "ntu1":
        return int(action)
    if space == "ntu0":
        return int(action) - 1
    raise ValueError(f"unknown NTU label space {space!r} ({', '.join(NTU_LABEL_SPACES)})")


def label_space_record(classes: str, space: str, dataset: str = "ntu") -> dict[str, Any]:
    """What the output metadata says about the labels (``first_id``: the ``y`` of class 0)."""
    ids = CLASS_LISTS[classes] if dataset == "ntu" else None
    return {"dataset": dataset, "class_list": classes, "space": space, "first_id": first_class_id(space),
            "num_classes": len(ids) if ids and space == "position0" else (120 if dataset == "ntu" else None)}


def humanact12_label(labels: list[dict[str, Any]], space: str, clip_id: str) -> int:
    """A HumanAct12 clip's ``y`` in ``space``: ``coarse1`` (default; the action code's first two
    digits, 1..12, for DSAG's loader, which subtracts 1), ``coarse0`` (0..11, ACTOR's and
    Action2Motion's ``y``), ``fine1`` / ``fine0`` (the 34 fine codes in sorted order, 1- / 0-based)."""
    from stages.readers.humanact12 import COARSE_SPACE, FINE_SPACE

    if space not in HUMANACT12_LABEL_SPACES:
        raise ValueError(f"unknown HumanAct12 label space {space!r} ({', '.join(HUMANACT12_LABEL_SPACES)})")
    want = COARSE_SPACE if space.startswith("coarse") else FINE_SPACE
    for lab in labels:
        if lab["space"] == want:
            return int(lab["id"]) + first_class_id(space)
    raise ValueError(f"{clip_id}: no {want} label in the clip record (labels: {[lab['space'] for lab in labels]})")


def _humanact12_clip_space(space: str) -> str | None:
    from stages.readers.humanact12 import COARSE_SPACE, FINE_SPACE

    return COARSE_SPACE if space.startswith("coarse") else FINE_SPACE if space.startswith("fine") else None


def clip_label_space(record: dict[str, Any] | None) -> str | None:
    """The clip records' label space that a HumanAct12-Xpose ``label_space`` record counts in
    (``humanact12_coarse`` / ``humanact12_fine``); None for NTU (its names come from the action id)."""
    record = record or {}
    if record.get("dataset") != "humanact12":
        return None
    return record.get("clip_space") or _humanact12_clip_space(str(record.get("space", "")))


def humanact12_label_space_record(space: str) -> dict[str, Any]:
    """The metadata of HumanAct12-Xpose labels; ``clip_space``: the clip records' label space."""
    return {"dataset": "humanact12", "space": space, "first_id": first_class_id(space),
            "clip_space": _humanact12_clip_space(space)}


def cross_setup_split(name: str) -> str:
    """Released split: even setup id = train, odd = test [V]."""
    from stages.readers.ntu_naming import ntu120_xset_split

    return ntu120_xset_split(name)


def crop_or_pad(arrays: dict[str, np.ndarray], length: int, fill: dict[str, Any] | None = None
                ) -> tuple[dict[str, np.ndarray], int]:
    """Crop every array's first axis to ``length`` or pad it (with ``fill[name]``, default 0).
    Returns the arrays and the number of real frames."""
    fill = fill or {}
    n = min(next(iter(arrays.values())).shape[0], length) if arrays else 0
    out = {}
    for name, a in arrays.items():
        cropped = a[:length]
        if cropped.shape[0] < length:
            pad = np.empty((length - cropped.shape[0], *a.shape[1:]), a.dtype)
            pad[...] = fill.get(name, 0)
            cropped = np.concatenate([cropped, pad])
        out[name] = np.ascontiguousarray(cropped)
    return out, n


def released_length(n_real: int, length: int) -> int:
    """The released ``getLength``: the index of the last frame that differs from its predecessor.
    With zero padding after ``n_real`` real frames that is ``n_real`` (the first zero frame), but a
    full-length sequence gets ``length - 1``: its last frame counts as padding [V, oracle README]."""
    return n_real if n_real < length else length - 1


def length_code(n_real: int, length: int) -> np.ndarray:
    """DSAG's length code (T, 1): t / L clipped to 1, the last entry forced to 1 (§2.1), with L the
    released length of the sequence."""
    L = max(released_length(n_real, length), 1)
    code = np.minimum(np.arange(length, dtype=np.float64) / L, 1.0)
    code[-1] = 1.0
    return code[:, None].astype(np.float32)
