"""Which NTU samples an Xpose dataset keeps, their labels, split, and the crop/pad to the model length.

Class lists (NTU action ids, 1-based; models_dsag_umcvae.md §1.1, §8 item 5):

* ``released94``: the released DSAG ``select_classes``, NTU 1-49 and 61-105. It drops **all** 26
  two-person classes, not only the contact ones [V].
* ``no_contact``: the paper's wording, "omits two-person contact classes" [P]: every class but
  :data:`CONTACT_CLASSES`. That list is ours [I]: the mutual classes whose names (NTU README) say
  the two bodies touch, directly or by handing an object over.
* ``all``: the 120 classes.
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


def label_of(action: int, classes: str, space: str) -> int:
    """``position0``: index in the class list (the released 0..93); ``ntu1``: the NTU id (1-based,
    what DSAG's ``pose.py`` expects); ``ntu0``: the NTU id minus 1."""
    if space == "position0":
        return CLASS_LISTS[classes].index(action)
    if space == "ntu1":
        return int(action)
    if space == "ntu0":
        return int(action) - 1
    raise ValueError(f"unknown label space {space!r} (position0, ntu1, ntu0)")


def label_space_record(classes: str, space: str, dataset: str = "ntu") -> dict[str, Any]:
    """What the output metadata says about the labels."""
    ids = CLASS_LISTS[classes] if dataset == "ntu" else None
    return {"dataset": dataset, "class_list": classes, "space": space,
            "num_classes": len(ids) if ids and space == "position0" else (120 if dataset == "ntu" else None)}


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
