"""Batched forward kinematics and bone measurements on kinematic trees.

Conventions (column vectors, the SMPL-style rigid chain):

- ``parents[j]`` is the parent of joint ``j``; exactly one joint has parent ``-1`` (the root).
- ``offsets[j]`` is joint ``j``'s rest position relative to its parent, expressed in the parent's
  frame; the root's offset is its rest position.
- A joint's local rotation turns its children: ``G[root] = R[root]``,
  ``G[j] = G[parent] @ R[j]`` and ``p[j] = p[parent] + G[parent] @ offsets[j]``,
  ``p[root] = offsets[root] + root_translation``.

Every function accepts any number of leading batch dimensions (clips, frames, people, ...),
computes in float64 and returns the input's floating dtype (float64 for integer input). The only
Python loop is over joints, in topological order.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["topological_order", "forward_kinematics", "bone_lengths", "offsets_from_joints"]


def topological_order(parents: Sequence[int]) -> tuple[int, ...]:
    """Joint indices ordered so that every parent comes before its children.

    Raises ValueError unless ``parents`` describes one tree: a single root (parent -1), every
    other parent a valid joint index, and no cycles.
    """
    parents = [int(p) for p in parents]
    n = len(parents)
    if n == 0:
        raise ValueError("parents is empty")
    roots = [j for j, p in enumerate(parents) if p == -1]
    if len(roots) != 1:
        raise ValueError(f"expected exactly one root (parent -1), found {len(roots)}: {roots}")
    bad = [j for j, p in enumerate(parents) if p != -1 and not 0 <= p < n]
    if bad:
        raise ValueError(f"parent index out of range for joints {bad}")
    children: list[list[int]] = [[] for _ in range(n)]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    order = [roots[0]]
    for j in order:  # breadth-first; the list grows while it is walked
        order.extend(children[j])
    if len(order) != n:
        unreached = sorted(set(range(n)) - set(order))
        raise ValueError(f"parents contain a cycle: joints {unreached} are not reachable from the root")
    return tuple(order)


def _float_dtype(*arrays: np.ndarray) -> np.dtype:
    dtype = np.result_type(*arrays)
    return dtype if np.issubdtype(dtype, np.floating) else np.dtype(np.float64)


def forward_kinematics(local_rotations, offsets, parents: Sequence[int],
                       root_translation=None) -> np.ndarray:
    """Joint positions (..., J, 3) from local rotations (..., J, 3, 3) and bone offsets.

    ``offsets`` is (J, 3) (one skeleton for the whole batch) or (..., J, 3) (per-sample skeletons,
    broadcast against the rotations' batch dims). ``root_translation`` (..., 3) is added to the
    root's offset; None means no translation. See the module docstring for the conventions.
    """
    rot_in = np.asarray(local_rotations)
    off_in = np.asarray(offsets)
    arrays = [rot_in, off_in]
    if root_translation is not None:
        arrays.append(np.asarray(root_translation))
    out_dtype = _float_dtype(*arrays)
    order = topological_order(parents)
    n = len(order)
    if rot_in.ndim < 3 or rot_in.shape[-3:] != (n, 3, 3):
        raise ValueError(f"local_rotations must be (..., {n}, 3, 3), got {rot_in.shape}")
    if off_in.ndim < 2 or off_in.shape[-2:] != (n, 3):
        raise ValueError(f"offsets must be ({n}, 3) or (..., {n}, 3), got {off_in.shape}")
    rot = rot_in.astype(np.float64, copy=False)
    off = off_in.astype(np.float64, copy=False)
    batch_shapes = [rot.shape[:-3], off.shape[:-2]]
    trans = None
    if root_translation is not None:
        trans = arrays[2].astype(np.float64, copy=False)
        if trans.ndim < 1 or trans.shape[-1] != 3:
            raise ValueError(f"root_translation must be (..., 3), got {trans.shape}")
        batch_shapes.append(trans.shape[:-1])
    batch = np.broadcast_shapes(*batch_shapes)

    glob = np.empty(batch + (n, 3, 3))
    pos = np.empty(batch + (n, 3))
    for j in order:
        p = int(parents[j])
        if p < 0:
            glob[..., j, :, :] = rot[..., j, :, :]
            pos[..., j, :] = off[..., j, :] if trans is None else off[..., j, :] + trans
        else:
            glob[..., j, :, :] = glob[..., p, :, :] @ rot[..., j, :, :]
            pos[..., j, :] = pos[..., p, :] + (glob[..., p, :, :] @ off[..., j, :, None])[..., 0]
    return pos.astype(out_dtype, copy=False)


def _parent_index(parents: Sequence[int]) -> tuple[np.ndarray, int]:
    """Parents as an index array with the root pointing at itself, and the root's index."""
    order = topological_order(parents)
    idx = np.asarray([int(p) for p in parents])
    idx[order[0]] = order[0]
    return idx, order[0]


def _check_joints(joints: np.ndarray, n: int, what: str) -> None:
    if joints.ndim < 2 or joints.shape[-2:] != (n, 3):
        raise ValueError(f"{what} must be (..., {n}, 3), got {joints.shape}")


def bone_lengths(joints, parents: Sequence[int]) -> np.ndarray:
    """Length of the bone from each joint's parent to the joint, (..., J); 0 for the root."""
    arr = np.asarray(joints)
    idx, _ = _parent_index(parents)
    _check_joints(arr, len(idx), "joints")
    x = arr.astype(np.float64, copy=False)
    lengths = np.linalg.norm(x - x[..., idx, :], axis=-1)
    return lengths.astype(_float_dtype(arr), copy=False)


def offsets_from_joints(rest_joints, parents: Sequence[int]) -> np.ndarray:
    """Offsets (..., J, 3) such that identity-rotation FK reproduces ``rest_joints``.

    ``offsets[j] = rest[j] - rest[parent[j]]`` and the root keeps its rest position; the result is
    in the world frame, which is the parent frame when the rest pose has identity rotations.
    """
    arr = np.asarray(rest_joints)
    idx, root = _parent_index(parents)
    _check_joints(arr, len(idx), "rest_joints")
    x = arr.astype(np.float64, copy=False)
    off = x - x[..., idx, :]
    off[..., root, :] = x[..., root, :]
    return off.astype(_float_dtype(arr), copy=False)
