"""Tiny synthetic SMPL / SMPL-H / SMPL-X model files in the native formats ``smplx`` loads.

Test helper, not a test module. The real model files are licensed and large; these are a few dozen
vertices with random (but well-formed) arrays, written with the same keys, shapes, dtypes and
containers as the official releases, so the real ``smplx`` loading and skinning code runs on them:

========  ==========================================  =============================================
kind      container (as released)                     keys written
========  ==========================================  =============================================
smpl      ``SMPL_<GENDER>.pkl``: a Python-2 pickle    v_template (V,3), f (F,3) uint32, J_regressor
          (protocol 2, read with latin1), the         (24,V) as a scipy.sparse CSC matrix, J (24,3),
          chumpy-free variant                         weights (V,24), kintree_table (2,24) with the
                                                      root's parent 4294967295, shapedirs (V,3,10),
                                                      posedirs (V,3,207), bs_style, bs_type
smplh     ``SMPLH_<GENDER>.pkl`` (MANO "models"       as smpl with 52 joints, posedirs (V,3,459),
          merge): pickle, as smpl                     hands_components{l,r} (45,45),
                                                      hands_mean{l,r} (45,), hands_coeffs{l,r}
smplh     AMASS "extended SMPL+H" ``model.npz``       as smpl with 52 joints, a dense J_regressor,
(amass)   (``<gender>/model.npz``)                    shapedirs (V,3,16), and *no* hand PCA arrays
smplx     ``SMPLX_<GENDER>.npz``                      as smpl with 55 joints, posedirs (V,3,486),
                                                      shapedirs (V,3,20) = 10 shape + 10 expression
                                                      columns (the v1.0 layout), hands_* arrays,
                                                      lmk_faces_idx (51,), lmk_bary_coords (51,3),
                                                      dynamic_lmk_faces_idx (79,17),
                                                      dynamic_lmk_bary_coords (79,17,3), vt, ft
========  ==========================================  =============================================

The kinematic trees are the ones in ``shared/docs/sources.md`` §6.1-6.3. ``SyntheticModel.arrays``
holds dense float64 copies of everything written, for computing expected values in tests.

``write_official_pickle`` writes the *original* SMPL / SMPL-H pickle layout instead: the arrays
wrapped in objects that pickle exactly as ``chumpy.ch.Ch`` (and, optionally, the reorderings
``chumpy.reordering.Select`` / ``transpose``) and a ``J_regressor`` that pickles as the old
``scipy.sparse.csc.csc_matrix``, with the state layouts those classes pickle, written without
chumpy (fake modules sit in ``sys.modules`` only while pickling).
"""

from __future__ import annotations

import contextlib
import pickle
import sys
import types
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SMPL_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)
_BODY22 = SMPL_PARENTS[:22]
SMPLH_PARENTS = _BODY22 + tuple(
    p for wrist, first in ((20, 22), (21, 37)) for f in range(5)
    for p in (wrist, first + 3 * f, first + 3 * f + 1))
SMPLX_PARENTS = _BODY22 + (15, 15, 15) + tuple(
    p for wrist, first in ((20, 25), (21, 40)) for f in range(5)
    for p in (wrist, first + 3 * f, first + 3 * f + 1))

PARENTS = {"smpl": SMPL_PARENTS, "smplh": SMPLH_PARENTS, "smplx": SMPLX_PARENTS}
DEFAULT_VERTICES = {"smpl": 40, "smplh": 60, "smplx": 64}
_ROOT_PARENT = 4294967295  # how the SMPL-family kintree_table marks the root (uint32 -1)


@dataclass(frozen=True)
class SyntheticModel:
    path: Path
    model_type: str
    arrays: dict  # dense float64 / int64 copies of what was written


def synthetic_model_arrays(model_type: str = "smpl", num_vertices: int | None = None,
                           num_betas: int = 10, num_expression: int = 10, with_hands: bool = True,
                           seed: int = 0) -> dict:
    """The arrays of a tiny random model of ``model_type`` (dense numpy, float64)."""
    if model_type not in PARENTS:
        raise ValueError(f"unknown model type {model_type!r}")
    parents = PARENTS[model_type]
    n_joints = len(parents)
    n_verts = num_vertices or DEFAULT_VERTICES[model_type]
    if n_verts < n_joints:
        raise ValueError(f"need at least {n_joints} vertices for {model_type}, got {n_verts}")
    rng = np.random.default_rng(seed)

    # A random tree of joints, then one anchor vertex per joint and extra vertices along bones.
    joints = np.zeros((n_joints, 3))
    joints[0] = (0.0, 0.9, 0.0)
    for j in range(1, n_joints):
        direction = rng.normal(size=3)
        joints[j] = joints[parents[j]] + direction / np.linalg.norm(direction) * rng.uniform(0.05, 0.3)
    verts = np.empty((n_verts, 3))
    weights = np.zeros((n_verts, n_joints))
    verts[:n_joints] = joints + rng.normal(scale=0.01, size=joints.shape)
    for j in range(n_joints):
        if parents[j] < 0:
            weights[j, j] = 1.0
        else:
            weights[j, j], weights[j, parents[j]] = 0.7, 0.3
    for v in range(n_joints, n_verts):
        j = int(rng.integers(1, n_joints))
        t = rng.uniform(0.2, 0.8)
        verts[v] = t * joints[j] + (1 - t) * joints[parents[j]] + rng.normal(scale=0.01, size=3)
        weights[v, j], weights[v, parents[j]] = t, 1 - t

    # Each joint regressed from its anchor (0.6) and the two nearest other vertices (0.2 each),
    # rows non-negative and summing to 1 like the real regressors.
    regressor = np.zeros((n_joints, n_verts))
    for j in range(n_joints):
        dist = np.linalg.norm(verts - joints[j], axis=1)
        dist[j] = np.inf
        near = np.argsort(dist)[:2]
        regressor[j, j] = 0.6
        regressor[j, near] += 0.2

    n_shape_cols = num_betas + (num_expression if model_type == "smplx" else 0)
    faces = np.stack([np.arange(n_verts - 2), np.arange(1, n_verts - 1), np.arange(2, n_verts)],
                     axis=1).astype(np.uint32)
    kintree = np.stack([np.array(parents, dtype=np.int64), np.arange(n_joints, dtype=np.int64)])
    kintree[0, 0] = _ROOT_PARENT
    arrays = {
        "v_template": verts,
        "f": faces,
        "J_regressor": regressor,
        "J": regressor @ verts,
        "weights": weights,
        "kintree_table": kintree,
        "shapedirs": rng.normal(scale=0.01, size=(n_verts, 3, n_shape_cols)),
        "posedirs": rng.normal(scale=0.002, size=(n_verts, 3, 9 * (n_joints - 1))),
    }
    if model_type in ("smplh", "smplx") and with_hands:
        for side in "lr":
            basis, _ = np.linalg.qr(rng.normal(size=(45, 45)))
            arrays[f"hands_components{side}"] = basis.T  # rows are the PCA components
            arrays[f"hands_mean{side}"] = rng.normal(scale=0.1, size=45)
            arrays[f"hands_coeffs{side}"] = rng.normal(scale=0.5, size=(8, 45))
    if model_type == "smplx":
        n_faces = faces.shape[0]
        arrays["lmk_faces_idx"] = rng.integers(0, n_faces, size=51).astype(np.int64)
        arrays["lmk_bary_coords"] = rng.dirichlet(np.ones(3), size=51)
        arrays["dynamic_lmk_faces_idx"] = rng.integers(0, n_faces, size=(79, 17)).astype(np.int64)
        arrays["dynamic_lmk_bary_coords"] = rng.dirichlet(np.ones(3), size=(79, 17))
        arrays["vt"] = rng.uniform(size=(n_verts, 2))
        arrays["ft"] = faces.copy()
    return arrays


def write_synthetic_model(folder, model_type: str = "smpl", gender: str = "neutral",
                          fmt: str | None = None, layout: str = "smplx", seed: int = 0,
                          num_vertices: int | None = None, num_betas: int | None = None,
                          with_hands: bool | None = None) -> SyntheticModel:
    """Write a tiny model into ``folder`` under the name ``smplx`` (or AMASS) looks for.

    ``fmt`` is "pkl" or "npz" (default: the real release's container: pkl for smpl/smplh, npz
    for smplx). ``layout="smplx"`` names the file ``<TYPE>_<GENDER>.<fmt>``; ``layout="amass"``
    (smplh only) writes ``<gender>/model.npz`` like AMASS's extended SMPL+H release, with 16 betas
    and no hand PCA arrays unless asked.
    """
    folder = Path(folder)
    if layout == "amass":
        if model_type != "smplh":
            raise ValueError("the AMASS layout exists for smplh only")
        fmt = "npz"
        num_betas = 16 if num_betas is None else num_betas
        with_hands = False if with_hands is None else with_hands
        path = folder / gender.lower() / "model.npz"
    elif layout == "smplx":
        fmt = fmt or ("npz" if model_type == "smplx" else "pkl")
        prefix = {"smpl": "SMPL", "smplh": "SMPLH", "smplx": "SMPLX"}[model_type]
        path = folder / f"{prefix}_{gender.upper()}.{fmt}"
    else:
        raise ValueError(f"unknown layout {layout!r}")
    arrays = synthetic_model_arrays(model_type, num_vertices=num_vertices,
                                    num_betas=10 if num_betas is None else num_betas,
                                    with_hands=True if with_hands is None else with_hands, seed=seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "pkl":
        import scipy.sparse

        data = dict(arrays)
        data["J_regressor"] = scipy.sparse.csc_matrix(arrays["J_regressor"])
        data["bs_style"] = "lbs"
        data["bs_type"] = "lrotmin"
        with open(path, "wb") as fh:
            pickle.dump(data, fh, protocol=2)
    elif fmt == "npz":
        data = dict(arrays)
        data["bs_style"] = np.array("lbs")
        data["bs_type"] = np.array("lrotmin")
        np.savez(path, **data)
    else:
        raise ValueError(f"unknown format {fmt!r}")
    return SyntheticModel(path=path, model_type=model_type, arrays=arrays)


# -- the original (chumpy) pickle layout ------------------------------------------------------------


def _chumpy_state(**terms) -> dict:
    """A chumpy object's pickled state: its terms plus the bookkeeping ``Ch.__getstate__`` keeps."""
    return {**terms, "_dirty_vars": set(terms), "_itr": None, "_depends_on_deps": {},
            "_make_dense": False, "_make_sparse": False}


def _named(cls, module: str, name: str):
    cls.__module__, cls.__name__, cls.__qualname__ = module, name, name
    return cls


class FakeCh:
    """Pickles as a leaf ``chumpy.ch.Ch``: state ``{'x': float64 array, ...}``."""

    def __init__(self, x):
        self.x = np.asarray(x, dtype=np.float64)

    def __getstate__(self):
        return _chumpy_state(x=self.x)


class FakeSelect:
    """Pickles as ``chumpy.reordering.Select``: ``a.ravel()[idxs].reshape(preferred_shape)``."""

    def __init__(self, a, idxs, preferred_shape):
        self.a, self.idxs, self.preferred_shape = a, np.asarray(idxs), tuple(preferred_shape)

    def __getstate__(self):
        return _chumpy_state(a=self.a, idxs=self.idxs, preferred_shape=self.preferred_shape)


class FakeTranspose:
    """Pickles as ``chumpy.reordering.transpose``: ``np.transpose(a, axes)``."""

    def __init__(self, a, axes):
        self.a, self.axes = a, tuple(axes)

    def __getstate__(self):
        return _chumpy_state(a=self.a, axes=self.axes)


class FakeChAdd:
    """Pickles as ``chumpy.ch_ops.add`` (a computed expression, ``a + b``)."""

    def __init__(self, a, b):
        self.a, self.b = a, b

    def __getstate__(self):
        return _chumpy_state(a=self.a, b=self.b)


class FakeOldCsc:
    """Pickles as the Python-2-era ``scipy.sparse.csc.csc_matrix`` (its ``__dict__`` state)."""

    def __init__(self, dense):
        import scipy.sparse

        m = scipy.sparse.csc_matrix(np.asarray(dense))
        self.state = {"_shape": m.shape, "maxprint": 50, "format": "csc", "data": m.data,
                      "indices": m.indices, "indptr": m.indptr}

    def __getstate__(self):
        return self.state


_named(FakeCh, "chumpy.ch", "Ch")
_named(FakeSelect, "chumpy.reordering", "Select")
_named(FakeTranspose, "chumpy.reordering", "transpose")
_named(FakeChAdd, "chumpy.ch_ops", "add")
_named(FakeOldCsc, "scipy.sparse.csc", "csc_matrix")
_FAKE_CLASSES = (FakeCh, FakeSelect, FakeTranspose, FakeChAdd, FakeOldCsc)


@contextlib.contextmanager
def _fake_modules():
    """Put the fake classes where pickle looks them up (``sys.modules``), then restore it."""
    missing = object()
    saved: dict[str, object] = {}
    try:
        for cls in _FAKE_CLASSES:
            parts = cls.__module__.split(".")
            for i in range(1, len(parts) + 1):
                name = ".".join(parts[:i])
                leaf = i == len(parts)
                if name in saved or (not leaf and sys.modules.get(name) is not None):
                    continue  # already faked, or a real parent package (scipy, scipy.sparse)
                saved[name] = sys.modules.get(name, missing)
                sys.modules[name] = types.ModuleType(name)
            setattr(sys.modules[cls.__module__], cls.__name__, cls)
        yield
    finally:
        for name, module in saved.items():
            if module is missing:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = module


def official_pickle_bytes(data: dict, protocol: int = 2) -> bytes:
    """``pickle.dumps(data)`` with the fake chumpy / old-scipy classes resolvable while pickling."""
    with _fake_modules():
        return pickle.dumps(data, protocol=protocol)


def write_official_pickle(folder, model_type: str = "smpl", gender: str = "neutral", seed: int = 0,
                          reorderings: bool = False, extra: dict | None = None,
                          protocol: int = 2) -> SyntheticModel:
    """Write ``<TYPE>_<GENDER>.pkl`` in the layout of the original SMPL / SMPL-H downloads.

    ``v_template``, ``shapedirs``, ``posedirs`` and ``weights`` are chumpy ``Ch`` arrays,
    ``J_regressor`` and ``J_regressor_prior`` old-scipy CSC matrices; ``f``, ``kintree_table``,
    ``J``, ``weights_prior``, ``vert_sym_idxs`` plain arrays, ``pose_training_info`` a dict,
    ``bs_style``/``bs_type`` strings; SMPL-H adds the plain hand PCA arrays. ``reorderings=True``
    stores ``posedirs`` as a ``Select`` and ``shapedirs`` as a ``transpose`` of ``Ch`` arrays.
    ``extra`` adds or replaces entries. The arrays equal ``synthetic_model_arrays(model_type,
    seed=seed)``, i.e. those of ``write_synthetic_model(..., fmt="npz", seed=seed)``.
    """
    if model_type not in ("smpl", "smplh"):
        raise ValueError("the chumpy pickle layout exists for smpl and smplh")
    arrays = synthetic_model_arrays(model_type, seed=seed)
    n_verts = arrays["v_template"].shape[0]
    data = {
        "v_template": FakeCh(arrays["v_template"]),
        "shapedirs": FakeCh(arrays["shapedirs"]),
        "posedirs": FakeCh(arrays["posedirs"]),
        "weights": FakeCh(arrays["weights"]),
        "J_regressor": FakeOldCsc(arrays["J_regressor"]),
        "J_regressor_prior": FakeOldCsc(arrays["J_regressor"]),
        "f": arrays["f"],
        "kintree_table": arrays["kintree_table"],
        "J": arrays["J"],
        "weights_prior": arrays["weights"].copy(),
        "vert_sym_idxs": np.arange(n_verts, dtype=np.int64)[::-1].copy(),
        "pose_training_info": {"nCameras": 4, "nSubjects": 2, "data_root": "/is/ps/shared"},
        "bs_style": "lbs",
        "bs_type": "lrotmin",
    }
    for key, value in arrays.items():
        if key.startswith("hands_"):
            data[key] = value
    if reorderings:
        posedirs = arrays["posedirs"]
        order = np.random.default_rng(seed + 1).permutation(posedirs.size)
        shuffled = np.empty(posedirs.size)
        shuffled[order] = posedirs.ravel()  # so that shuffled[order] == posedirs.ravel()
        data["posedirs"] = FakeSelect(FakeCh(shuffled), order, posedirs.shape)
        data["shapedirs"] = FakeTranspose(FakeCh(arrays["shapedirs"].transpose(2, 0, 1)), (1, 2, 0))
    data.update(extra or {})
    prefix = {"smpl": "SMPL", "smplh": "SMPLH"}[model_type]
    path = Path(folder) / f"{prefix}_{gender.upper()}.pkl"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(official_pickle_bytes(data, protocol))
    return SyntheticModel(path=path, model_type=model_type, arrays=arrays)
