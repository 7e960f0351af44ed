"""Two-person correspondence: which ExPose person slot is which Kinect body (models_dsag_umcvae.md §1.2).

Arrays are frame-major here: ExPose inputs are (F, S, ...) over S person slots, Kinect inputs
(F, K, ...) over K bodies; a missing person or body is a NaN row (or ``False`` in a presence mask).
A pairing is an ``order`` (F, K): the ExPose slot of each Kinect body per frame (-1: none), so
``apply_pairing(x, order)[f, k] = x[f, order[f, k]]``. Kinect bodies are never reordered.

Two rules:

* **position** (our default): pixel distance between each ExPose slot's image position (its
  ``center_px``, detection-box centre or projected pelvis) and each Kinect body's colour-image
  position (SpineBase ``colorX/colorY`` or the centre of its colour-coordinate box), solved as an
  assignment. ``scope="sequence"`` (default) decides once: ``vote="cost"`` runs
  ``scipy.optimize.linear_sum_assignment`` on the mean distance of every (slot, body) pair over
  the frames where both are present (with every person present this is the smallest sum of
  costs over frames); ``vote="majority"`` takes the most frequent per-frame assignment.
  ``scope="frame"`` solves every frame on its own (exact, all assignments enumerated and
  vectorised: the same result as the Hungarian algorithm per frame), which follows ExPose slots
  whose order changes from frame to frame; frames without a choice to make (at most one person
  on each side: the match would be forced) take the sequence's assignment.
* **facing** (the DSAG release, exactly): ExPose normal n_v = cross(l_shoulder - pelvis,
  r_shoulder - pelvis) from SMPL-X joints 16, 17, 0; Kinect normal n_k = cross(ShoulderRight -
  SpineBase, ShoulderLeft - SpineBase) from Kinect joints 8, 4, 0 (opposite operand order, as in
  the release); c_v = n_v(slot 0) x n_v(slot 1), c_k = n_k(body 0) x n_k(body 1); c_v . c_k > 0
  keep, < 0 swap, = 0 (a person missing) keep. ``method="facing"`` applies it per frame like
  DSAG; ``method="facing_first"`` decides once from frame 0 like MUGL's ``map_root.py``.
  Caveat (measured in tests/test_xpose_pairing.py, see docs/xpose.md): for upright people c is
  vertical, so the sign flips with the vertical axis: with ExPose joints in the OpenCV camera
  frame (y down) and Kinect joints in Kinect space (y up) the rule swaps *correct* orders; with both
  in one y-up frame it is right. Facing each other or side by side facing the same way, the two
  normals are (anti)parallel, c is about zero and the decision is noise.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

EXPOSE_PELVIS, EXPOSE_L_SHOULDER, EXPOSE_R_SHOULDER = 0, 16, 17  # SMPL-X (sources.md §6.3)
KINECT_SPINE_BASE, KINECT_SHOULDER_LEFT, KINECT_SHOULDER_RIGHT = 0, 4, 8  # Kinect v2 (sources.md §6.4)
UNSEEN_PAIR_COST = 1e9  # pixels: cost of a (slot, body) pair never present in the same frame
MAX_PERSONS = 6


# -- facing rule (the release's) --------------------------------------------------------------------
def expose_facing_normals(joints: np.ndarray) -> np.ndarray:
    """(..., J, 3) SMPL-X joints -> (..., 3) cross(l_shoulder - pelvis, r_shoulder - pelvis)."""
    j = np.asarray(joints, np.float64)
    pelvis = j[..., EXPOSE_PELVIS, :]
    return np.cross(j[..., EXPOSE_L_SHOULDER, :] - pelvis, j[..., EXPOSE_R_SHOULDER, :] - pelvis)


def kinect_facing_normals(joints: np.ndarray) -> np.ndarray:
    """(..., 25, 3) Kinect joints -> (..., 3) cross(ShoulderRight - SpineBase, ShoulderLeft - SpineBase)."""
    j = np.asarray(joints, np.float64)
    base = j[..., KINECT_SPINE_BASE, :]
    return np.cross(j[..., KINECT_SHOULDER_RIGHT, :] - base, j[..., KINECT_SHOULDER_LEFT, :] - base)


def _two(arr: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(arr, np.float64)
    if arr.ndim != 4 or arr.shape[1] != 2 or arr.shape[3] != 3:
        raise ValueError(f"{what}: expected (F, 2, J, 3) joints of two persons, got shape {arr.shape}")
    return arr


def facing_products(expose_joints: np.ndarray, kinect_joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """c_v (F, 3) and c_k (F, 3): the cross products of the two persons' facing normals per side."""
    nv = expose_facing_normals(_two(expose_joints, "expose_joints"))
    nk = kinect_facing_normals(_two(kinect_joints, "kinect_joints"))
    if nv.shape[0] != nk.shape[0]:
        raise ValueError(f"facing rule: {nv.shape[0]} ExPose frames but {nk.shape[0]} Kinect frames")
    return np.cross(nv[:, 0], nv[:, 1]), np.cross(nk[:, 0], nk[:, 1])


def facing_decisions(expose_joints: np.ndarray, kinect_joints: np.ndarray) -> np.ndarray:
    """(F,) int8 per frame: +1 keep the ExPose order, -1 swap, 0 undecided (c_v . c_k is 0 or NaN)."""
    cv, ck = facing_products(expose_joints, kinect_joints)
    dot = np.einsum("fi,fi->f", cv, ck)
    return np.where(np.isfinite(dot), np.sign(dot), 0).astype(np.int8)


def facing_sines(expose_joints: np.ndarray, kinect_joints: np.ndarray) -> np.ndarray:
    """(F, 2) |sin| of the angle between the two persons' facing normals, ExPose and Kinect side.

    Near 0 (facing each other, or side by side facing the same way) the rule's sign is noise."""
    ns = []
    for normals in (expose_facing_normals(_two(expose_joints, "expose_joints")),
                    kinect_facing_normals(_two(kinect_joints, "kinect_joints"))):
        c = np.linalg.norm(np.cross(normals[:, 0], normals[:, 1]), axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            ns.append(c / (np.linalg.norm(normals[:, 0], axis=-1) * np.linalg.norm(normals[:, 1], axis=-1)))
    return np.stack(ns, axis=1)


def facing_order(decisions: np.ndarray, variant: str = "frame") -> np.ndarray:
    """(F, 2) order from facing decisions: ``"frame"`` per frame (DSAG), ``"first"`` frame 0 for all (MUGL)."""
    d = np.asarray(decisions).astype(np.int8)
    if variant == "first":
        d = np.full_like(d, d[0] if len(d) else 0)
    elif variant != "frame":
        raise ValueError(f"facing variant must be 'frame' or 'first', got {variant!r}")
    return np.where((d < 0)[:, None], np.array([1, 0]), np.array([0, 1])).astype(np.int64)


# -- position rule ----------------------------------------------------------------------------------
def box_centers(boxes: np.ndarray) -> np.ndarray:
    """(..., 4) boxes (x0, y0, x1, y1) -> (..., 2) centres (NaN stays NaN)."""
    b = np.asarray(boxes, np.float64)
    return np.stack([(b[..., 0] + b[..., 2]) / 2, (b[..., 1] + b[..., 3]) / 2], axis=-1)


def kinect_pixel_centers(color_xy: np.ndarray, frame_ids, *, mode: str = "spine_base", scale=1.0,
                         out_of_range: str = "error") -> np.ndarray:
    """Kinect bodies' image positions (F, P, 2) at ``frame_ids`` from ``color_xy`` (P, T, 25, 2).

    ``mode="spine_base"``: SpineBase's colour pixel; ``"box"``: centre of the body's joint box
    (``frames.crop_boxes`` without margin). Missing joints (NaN or (0, 0)) give NaN. ``scale``
    (a number or (sx, sy)) maps the 1920x1080 colour pixels to the resolution ExPose saw."""
    from stages.xpose.frames import crop_boxes
    from stages.xpose.trajectory import take_frames

    xy = np.asarray(color_xy, np.float64)
    if xy.ndim != 4 or xy.shape[-1] != 2:
        raise ValueError(f"kinect_pixel_centers: expected color_xy (P, T, 25, 2), got {xy.shape}")
    if mode == "spine_base":
        pts = xy[:, :, KINECT_SPINE_BASE]
        pts = np.where((np.isfinite(pts).all(-1) & (pts != 0).any(-1))[..., None], pts, np.nan)
        pts = pts * np.broadcast_to(np.asarray(scale, np.float64), (2,))
    elif mode == "box":
        pts = box_centers(crop_boxes(xy, margin=0.0, scale=scale)).swapaxes(0, 1)  # (P, T, 2)
    else:
        raise ValueError(f"kinect_pixel_centers: mode must be 'spine_base' or 'box', got {mode!r}")
    return take_frames(pts, frame_ids, out_of_range=out_of_range, name="kinect_pixel_centers").swapaxes(0, 1)


def kinect_frames(joints: np.ndarray, valid: np.ndarray, frame_ids, *, persons: int = 2,
                  out_of_range: str = "error") -> np.ndarray:
    """Kinect joints (P, T, 25, 3) at ``frame_ids`` as (F, persons, 25, 3), NaN where a body is absent."""
    from stages.xpose.trajectory import take_frames

    j = take_frames(joints, frame_ids, out_of_range=out_of_range, name="kinect_frames")
    ok = take_frames(np.asarray(valid, np.float64), frame_ids, out_of_range=out_of_range) == 1
    j[~ok] = np.nan
    P = j.shape[0]
    if P > persons:
        raise ValueError(f"kinect_frames: {P} bodies do not fit persons={persons}")
    j = np.concatenate([j, np.full((persons - P,) + j.shape[1:], np.nan)])
    return j.swapaxes(0, 1)


def pixel_costs(expose_xy: np.ndarray, kinect_xy: np.ndarray, expose_present=None, kinect_present=None) -> np.ndarray:
    """(F, S, K) pixel distances between ExPose slots (F, S, 2) and Kinect bodies (F, K, 2); NaN if either is absent."""
    ex = _points(expose_xy, expose_present, "expose_xy")
    kn = _points(kinect_xy, kinect_present, "kinect_xy")
    if ex.shape[0] != kn.shape[0]:
        raise ValueError(f"pixel_costs: {ex.shape[0]} ExPose frames but {kn.shape[0]} Kinect frames")
    return np.linalg.norm(ex[:, :, None] - kn[:, None], axis=-1)


def _points(xy, present, what: str) -> np.ndarray:
    xy = np.array(xy, np.float64)
    if xy.ndim != 3 or xy.shape[-1] != 2 or not 1 <= xy.shape[1] <= MAX_PERSONS:
        raise ValueError(f"{what}: expected (F, persons, 2) pixel positions with 1-{MAX_PERSONS} persons, "
                         f"got {xy.shape}")
    if present is not None:
        present = np.asarray(present, bool)
        if present.shape != xy.shape[:2]:
            raise ValueError(f"{what}: presence mask {present.shape} does not match {xy.shape[:2]}")
        xy[~present] = np.nan
    xy[~np.isfinite(xy).all(-1)] = np.nan
    return xy


def candidate_orders(slots: int, bodies: int) -> np.ndarray:
    """(Q, bodies) every assignment of distinct slots to bodies (-1: none), closest to identity first."""
    n = min(slots, bodies)
    cands = [o for o in itertools.product(range(-1, slots), repeat=bodies)
             if sum(a >= 0 for a in o) == n and len({a for a in o if a >= 0}) == n]
    cands.sort(key=lambda o: (sum(a != k for k, a in enumerate(o)), o))
    return np.array(cands, np.int64).reshape(len(cands), bodies)


def _order_costs(costs: np.ndarray, cands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame and candidate: summed cost of the present pairs (F, Q) and their count (F, Q)."""
    K = cands.shape[1]
    g = costs[:, np.maximum(cands, 0), np.arange(K)[None]]  # (F, Q, K)
    real = np.isfinite(g) & (cands >= 0)[None]
    return np.where(real, g, 0.0).sum(-1), real.sum(-1)


def frame_assignment(costs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame optimal assignment of (F, S, K) costs: order (F, K) and margin (F,) to the runner-up.

    Assignments matching the most present (slot, body) pairs win, then the smallest cost; ties go
    to the assignment closest to identity. The margin is NaN when nothing competes."""
    F, S, K = costs.shape
    cands = candidate_orders(S, K)
    total, matched = _order_costs(costs, cands)
    total = np.where(matched == matched.max(axis=1, keepdims=True), total, np.inf)
    best = np.argmin(total, axis=1)
    ranked = np.sort(total, axis=1)
    margin = ranked[:, 1] - ranked[:, 0] if len(cands) > 1 else np.full(F, np.nan)
    margin = np.where(np.isfinite(margin) & (matched.max(axis=1) > 0), margin, np.nan)
    return cands[best], margin


def sequence_assignment(costs: np.ndarray, *, vote: str = "cost", decidable: np.ndarray | None = None
                        ) -> tuple[np.ndarray, float, np.ndarray]:
    """One assignment for the whole sequence: order (K,), margin (px), mean pair costs (S, K).

    ``vote="cost"``: Hungarian assignment (``linear_sum_assignment``) on each pair's mean cost over
    the frames where both are present (pairs never seen together cost ``UNSEEN_PAIR_COST``); the
    margin is the runner-up assignment's extra mean cost. ``vote="majority"``: the most frequent
    per-frame assignment over ``decidable`` frames (ties: closest to identity); the margin is its
    lead in frames. Nothing to go on: identity, margin NaN."""
    from scipy.optimize import linear_sum_assignment

    F, S, K = costs.shape
    cands = candidate_orders(S, K)
    seen = np.isfinite(costs).sum(axis=0)
    with np.errstate(invalid="ignore"):
        mean = np.where(seen > 0, np.nansum(costs, axis=0) / np.maximum(seen, 1), np.nan)
    if vote == "majority":
        orders, _ = frame_assignment(costs)
        use = np.ones(F, bool) if decidable is None else np.asarray(decidable, bool)
        hits = (orders[use][:, None, :] == cands[None]).all(-1).sum(axis=0) if use.any() else np.zeros(len(cands))
        if hits.sum():
            q = int(np.argmax(hits))
            ranked = np.sort(hits)[::-1]
            return cands[q], float(ranked[0] - (ranked[1] if len(ranked) > 1 else 0)), mean
    elif vote != "cost":
        raise ValueError(f"vote must be 'cost' or 'majority', got {vote!r}")
    if not np.isfinite(mean).any():
        return cands[0], float("nan"), mean
    filled = np.where(np.isfinite(mean), mean, UNSEEN_PAIR_COST)
    rows, cols = linear_sum_assignment(filled)
    order = np.full(K, -1, np.int64)
    order[cols] = rows
    seq = np.array([sum(filled[o, k] for k, o in enumerate(c) if o >= 0) for c in cands])
    q = int(np.flatnonzero((cands == order).all(-1))[0])
    if seq[0] <= seq[q]:  # exact tie: keep the identity-closest assignment
        q = 0
    ranked = np.sort(seq)
    margin = float(ranked[1] - ranked[0]) if len(seq) > 1 else float("nan")
    return cands[q], (margin if margin < UNSEEN_PAIR_COST / 2 else float("inf")), mean


# -- result -----------------------------------------------------------------------------------------
@dataclass
class Pairing:
    """Which ExPose slot each Kinect body is, per frame, and how the decision was reached."""

    order: np.ndarray  # (F, K) slot of each Kinect body (-1: none); constant rows when decided per sequence
    method: str  # "position", "facing" or "facing_first"
    scope: str  # "sequence" or "frame" (of the position rule); "frame"/"first" for the facing rules
    facing: np.ndarray | None = None  # (F,) int8 release decisions: +1 keep, -1 swap, 0 undecided
    facing_sine: np.ndarray | None = None  # (F, 2) |sin| between the two normals, ExPose and Kinect side
    agreement: float | None = None  # facing vs per-frame position rule, over frames both decide
    agreement_frames: int = 0
    costs: np.ndarray | None = None  # (F, S, K) pixel distances
    pair_costs: np.ndarray | None = None  # (S, K) mean distance of each pair over frames both are present
    frame_order: np.ndarray | None = None  # (F, K) the position rule solved per frame
    frame_margin_px: np.ndarray | None = None  # (F,) per-frame runner-up extra cost
    margin: float = float("nan")  # sequence decision: px (vote "cost") or frames (vote "majority")
    decidable: np.ndarray | None = None  # (F,) the position rule has a choice to make in this frame
    frame_consistency: float | None = None  # decidable frames whose per-frame assignment equals ``order``
    single_person: np.ndarray | None = None  # (F,) fewer than two ExPose persons or Kinect bodies present
    notes: list[str] = field(default_factory=list)

    @property
    def swapped(self) -> np.ndarray:
        """(F,) bool: the order is not the identity."""
        return (self.order != np.arange(self.order.shape[1])[None]).any(axis=1)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (for a sample's ``meta``)."""
        def num(x):
            return None if x is None or not np.isfinite(x) else round(float(x), 6)

        return {"method": self.method, "scope": self.scope, "swapped_frames": int(self.swapped.sum()),
                "frames": int(self.order.shape[0]), "agreement": num(self.agreement),
                "agreement_frames": self.agreement_frames, "margin": num(self.margin),
                "frame_consistency": num(self.frame_consistency),
                "single_person_frames": None if self.single_person is None else int(self.single_person.sum()),
                "order": self.order[0].tolist() if len(self.order) else [], "notes": list(self.notes)}


def pair_persons(expose_xy: np.ndarray | None = None, kinect_xy: np.ndarray | None = None, *,
                 expose_joints: np.ndarray | None = None, kinect_joints: np.ndarray | None = None,
                 method: str = "position", scope: str = "sequence", vote: str = "cost",
                 expose_present: np.ndarray | None = None, kinect_present: np.ndarray | None = None) -> Pairing:
    """Pair ExPose slots with Kinect bodies (see the module docstring).

    ``expose_xy`` (F, S, 2) / ``kinect_xy`` (F, K, 2) pixel positions drive the position rule;
    ``expose_joints`` (F, 2, J, 3) SMPL-X / ``kinect_joints`` (F, 2, 25, 3) drive the facing rule.
    Whatever is given is computed and compared (``agreement``); ``method`` picks the order used."""
    if method not in ("position", "facing", "facing_first"):
        raise ValueError(f"method must be 'position', 'facing' or 'facing_first', got {method!r}")
    if scope not in ("sequence", "frame"):
        raise ValueError(f"scope must be 'sequence' or 'frame', got {scope!r}")
    has_pos = expose_xy is not None and kinect_xy is not None
    has_face = expose_joints is not None and kinect_joints is not None
    if method == "position" and not has_pos:
        raise ValueError("pair_persons: the position rule needs expose_xy and kinect_xy")
    if method != "position" and not has_face:
        raise ValueError(f"pair_persons: method {method!r} needs expose_joints and kinect_joints")
    out = Pairing(order=np.zeros((0, 2), np.int64), method=method, scope=scope)
    position_order = None
    if has_pos:
        costs = pixel_costs(expose_xy, kinect_xy, expose_present, kinect_present)
        F, S, K = costs.shape
        ex_n = np.isfinite(_points(expose_xy, expose_present, "expose_xy")).all(-1).sum(1)
        kn_n = np.isfinite(_points(kinect_xy, kinect_present, "kinect_xy")).all(-1).sum(1)
        decidable = (ex_n >= 1) & (kn_n >= 1) & (np.maximum(ex_n, kn_n) >= 2)
        frame_order, frame_margin = frame_assignment(costs)
        seq, margin, out.pair_costs = sequence_assignment(costs, vote=vote, decidable=decidable)
        if scope == "frame":  # frames without a choice (one person each side, or none) take the sequence's
            position_order = np.where(decidable[:, None], frame_order, seq[None])
            margin = float(np.nanmedian(frame_margin[decidable])) if decidable.any() else float("nan")
        else:
            position_order = np.broadcast_to(seq, (F, K)).copy()
        out.costs, out.frame_order, out.frame_margin_px, out.margin = costs, frame_order, frame_margin, margin
        out.decidable = decidable
        out.single_person = (ex_n < 2) | (kn_n < 2)
        if decidable.any():
            out.frame_consistency = float((frame_order[decidable] == position_order[decidable]).all(-1).mean())
            if scope == "sequence" and out.frame_consistency < 1.0:
                out.notes.append(f"{int((~(frame_order == position_order).all(-1))[decidable].sum())} of "
                                 f"{int(decidable.sum())} frames prefer another assignment (ExPose slot order "
                                 f"changing mid-sequence?); scope='frame' follows it")
        else:
            out.notes.append("position rule: no frame with a choice to make (at most one person on each side)")
    if has_face:
        facing = facing_decisions(expose_joints, kinect_joints)
        out.facing, out.facing_sine = facing, facing_sines(expose_joints, kinect_joints)
        if out.single_person is None:
            ex = np.isfinite(np.asarray(expose_joints, np.float64)).all(axis=(2, 3)).sum(1)
            kn = np.isfinite(np.asarray(kinect_joints, np.float64)).all(axis=(2, 3)).sum(1)
            out.single_person = (ex < 2) | (kn < 2)
        if has_pos:
            if out.frame_order.shape[1:] != (2,) or out.costs.shape[1] != 2:
                raise ValueError("pair_persons: the facing rule compares two ExPose slots with two Kinect bodies")
            both = (facing != 0) & out.decidable
            out.agreement_frames = int(both.sum())
            if both.any():
                keep = (out.frame_order == np.array([0, 1])).all(-1)
                out.agreement = float(((facing > 0) == keep)[both].mean())
    if method == "position":
        out.order = position_order
    else:
        out.order = facing_order(out.facing, "frame" if method == "facing" else "first")
        out.scope = "frame" if method == "facing" else "first"
    return out


def apply_pairing(arr: np.ndarray, order: np.ndarray, fill: Any = None) -> np.ndarray:
    """Reorder the slot axis of ``arr`` (F, S, ...) to Kinect body order: out[f, k] = arr[f, order[f, k]].

    ``order`` is (F, K) or (K,) for every frame; -1 entries get ``fill`` (default NaN for float
    arrays, 0 / False otherwise)."""
    arr = np.asarray(arr)
    order = np.asarray(order, np.int64)
    if arr.ndim < 2:
        raise ValueError(f"apply_pairing: expected an (F, slots, ...) array, got shape {arr.shape}")
    if order.ndim == 1:
        order = np.broadcast_to(order, (arr.shape[0], order.shape[0]))
    if order.ndim != 2 or order.shape[0] != arr.shape[0]:
        raise ValueError(f"apply_pairing: order {order.shape} does not match {arr.shape[0]} frames")
    if (order >= arr.shape[1]).any():
        raise ValueError(f"apply_pairing: order names slot {int(order.max())} but the array has {arr.shape[1]}")
    idx = np.maximum(order, 0).reshape(order.shape + (1,) * (arr.ndim - 2))
    out = np.take_along_axis(arr, np.broadcast_to(idx, order.shape + arr.shape[2:]), axis=1).copy()
    if (order < 0).any():
        if fill is None:
            fill = np.nan if np.issubdtype(arr.dtype, np.floating) else 0
        out[order < 0] = fill
    return out
