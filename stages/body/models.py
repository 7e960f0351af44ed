"""SMPL-family body models (through the ``smplx`` package) and a default rest skeleton.

Two ways to get joint positions:

* With a model file: :func:`load_body_model` reads an SMPL (24 joints), SMPL-H (52) or SMPL-X (55)
  model file, checks it and builds the real ``smplx`` model on the CPU in an explicit dtype;
  :func:`joints_from_pose` runs it over a clip's frames in chunks and returns (T, J, 3) numpy
  joints; :func:`rest_joints` gives the shaped rest skeleton ``J_regressor @ (v_template +
  shapedirs . betas)`` (DSAG's "mean_pose"). AMASS motions use SMPL-H, ExPose/DSAG use SMPL-X
  (shared/docs/sources.md §4.2, models_dsag_umcvae.md §1.1).
* Without one: :func:`default_rest_offsets` builds an SMPL (24), SMPL-H (52) or SMPL-X (55)
  T-pose skeleton from published segment-length ratios (Winter 2009, after Drillis & Contini
  1966) for a given stature (fingers, jaw and eyes placed by our own choice); clips built on it
  should record :data:`DEFAULT_REST_PROVENANCE`.

Model files, as ``smplx`` 0.1.28 reads them (its ``body_models.py``):

* keys every type needs: ``v_template`` (V,3), ``f`` (F,3), ``J_regressor`` (J,V) (dense or
  scipy.sparse), ``weights`` (V,J), ``kintree_table`` (2,J) (row 0 = parents), ``shapedirs``
  (V,3,S), ``posedirs`` (V,3,9(J-1));
* SMPL-H and SMPL-X add the hand PCA arrays ``hands_components{l,r}`` (45,45) and
  ``hands_mean{l,r}`` (45,); SMPL-X adds ``lmk_faces_idx`` and ``lmk_bary_coords`` and keeps its
  10 (or 100) expression directions in ``shapedirs`` after the 10 (or 300) shape directions;
* containers: SMPL ``.pkl`` (we also accept ``.npz``), SMPL-H ``.pkl`` or ``.npz``, SMPL-X
  ``.npz`` or ``.pkl``. Pickles are Python-2 pickles (read with latin1); the original SMPL and
  SMPL-H pickles hold ``chumpy.ch.Ch`` arrays (``v_template``, ``shapedirs``, ``posedirs``,
  ``weights``) and a ``scipy.sparse`` CSC ``J_regressor``; the SMPL-X ``.npz`` holds pickled
  dicts (``joint2num``, ``part2num``).
* Model files are untrusted input: nothing in one runs. A ``.pkl`` goes through the restricted
  unpickler (``stages/readers/safe_pickle.py``): chumpy objects and CSC matrices become inert
  stand-ins, rebuilt here as numpy arrays from their pickled state (``Ch`` -> its ``x``; the
  reorderings ``Select``/``transpose``/``Reshape`` of those; CSC -> dense) without importing
  chumpy or scipy; any other class is refused, naming the file. A computed chumpy expression in
  a key smplx uses is an error (clean the file with smplx's ``tools/clean_ch.py`` where you trust
  it); in other keys it is ignored. An ``.npz`` is read with ``allow_pickle=False``, and only the
  keys smplx uses (``_MODEL_KEYS``), so an object array there is refused naming file and key, and
  one elsewhere is never read. smplx never opens the file: SMPL/SMPL-H get the arrays as
  ``data_struct``, SMPL-X (which has no such argument) a private temporary ``.npz`` of them.
* AMASS's "extended SMPL+H" ``model.npz`` has no hand PCA arrays; with ``use_pca=False`` (the
  default, AMASS stores full axis-angle hand poses) we supply identity components and zero means.

Notes on ``smplx`` 0.1.28 behaviour that matter downstream:

* It converts every model array to float32 before building its buffers, so a float64 model
  computes in float64 on float32-rounded model data.
* A model whose ``shapedirs`` has fewer than 300 shape columns exposes at most 10 betas (AMASS's
  16-beta SMPL+H included); asking for more is an error here rather than a silent truncation.
* Its extra vertex-picked keypoints (OpenPose face/feet/fingertips, SMPL-X face landmarks) are
  not returned: :func:`joints_from_pose` returns the J kinematic-tree joints only, and the
  vertex-picked keypoints are switched off when loading (their vertex ids only exist on the
  full-resolution meshes).
"""

from __future__ import annotations

import functools

import contextlib
import io
import logging
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from schemas.skeletons import SMPL_24, SMPLH_52, SMPLX_55
from stages.readers.errors import ReaderError
from stages.readers.safe_pickle import PickledArrayError, StandIn, UnsafePickleError, load_array, load_pickle

__all__ = [
    "BodyModelConfig", "BodyModel", "BodyModelError", "BodyModelFileNotFound",
    "load_body_model", "joints_from_pose", "rest_joints",
    "SMPL24_JOINT_NAMES", "SMPL24_PARENTS", "SMPLH52_PARENTS", "SMPLX55_PARENTS", "MODEL_PARENTS",
    "DEFAULT_STATURE", "DEFAULT_REST_PROVENANCE", "WINTER_HEAD_JOINT_TO_VERTEX",
    "default_rest_offsets", "default_rest_joints", "default_rest_provenance",
]

log = logging.getLogger(__name__)

# ------------------------------------------------------------------------------------------------
# Kinematic trees: from the skeleton library (schemas/skeletons.py, sources.md §6.1-6.3)
# ------------------------------------------------------------------------------------------------

SMPL24_JOINT_NAMES = SMPL_24.names
SMPL24_PARENTS = SMPL_24.parents
SMPLH52_PARENTS = SMPLH_52.parents
SMPLX55_PARENTS = SMPLX_55.parents
MODEL_PARENTS = {"smpl": SMPL24_PARENTS, "smplh": SMPLH52_PARENTS, "smplx": SMPLX55_PARENTS}

# Body pose joints (after the root) and hand joints per side, as smplx's forward() expects them.
_BODY_POSE_JOINTS = {"smpl": 23, "smplh": 21, "smplx": 21}
_HAND_JOINTS = 15
_FILE_PREFIX = {"smpl": "SMPL", "smplh": "SMPLH", "smplx": "SMPLX"}

# ------------------------------------------------------------------------------------------------
# Errors and configuration
# ------------------------------------------------------------------------------------------------


class BodyModelError(ValueError):
    """A body-model file is missing, unreadable or malformed, or inputs do not fit the model."""


class BodyModelFileNotFound(BodyModelError, FileNotFoundError):
    """No model file exists where the configuration points."""


ModelType = Literal["smpl", "smplh", "smplx"]
Gender = Literal["neutral", "male", "female"]


def model_file_kind(rel: str) -> tuple[str, str] | None:
    """(model type, gender) of a body-model file from its name, as smplx and AMASS name them:
    ``SMPLH_MALE.pkl``, ``smplx/SMPLX_NEUTRAL.npz``, ``[smplh/]male/model.npz`` (SMPL+H); else None."""
    from pathlib import PurePosixPath

    path = PurePosixPath(rel.lower())
    stem = path.name.split(".")[0]
    parts = stem.split("_")
    if len(parts) == 2 and parts[0] in MODEL_PARENTS and parts[1] in ("male", "female", "neutral"):
        return parts[0], parts[1]
    if stem == "model" and len(path.parts) >= 2 and path.parts[-2] in ("male", "female", "neutral"):
        # AMASS's extended SMPL+H release: [smplh/]<gender>/model.npz
        kind = path.parts[-3] if len(path.parts) >= 3 and path.parts[-3] in MODEL_PARENTS else "smplh"
        return kind, path.parts[-2]
    return None


@dataclass(frozen=True)
class BodyModelConfig:
    """Which body model to load and how.

    ``path`` is a model file, or a folder searched the way ``smplx`` does
    (``<TYPE>_<GENDER>.pkl|npz``, also inside a ``smpl``/``smplh``/``smplx`` sub-folder) and the
    way AMASS ships SMPL+H (``<gender>/model.npz``). ``num_betas`` is how many shape coefficients
    the model uses. ``flat_hand_mean=True`` means hand poses are relative to the flat hand (AMASS
    and ExPose/DSAG); ``use_pca`` switches hand poses to ``num_pca_comps`` PCA coefficients.
    ``chunk_frames`` bounds how many frames one forward pass skins (memory: an SMPL-X frame
    needs about 1 MB).
    """

    model_type: ModelType
    path: str | os.PathLike
    gender: Gender = "neutral"
    num_betas: int = 10
    dtype: Literal["float32", "float64"] = "float32"
    flat_hand_mean: bool = True
    use_pca: bool = False
    num_pca_comps: int = 6
    chunk_frames: int = 256

    def __post_init__(self) -> None:
        if self.model_type not in MODEL_PARENTS:
            raise BodyModelError(f"model_type must be one of smpl, smplh, smplx, got {self.model_type!r}")
        if self.gender not in ("neutral", "male", "female"):
            raise BodyModelError(f"gender must be neutral, male or female, got {self.gender!r}")
        if self.dtype not in ("float32", "float64"):
            raise BodyModelError(f"dtype must be float32 or float64, got {self.dtype!r}")
        for name in ("num_betas", "num_pca_comps", "chunk_frames"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise BodyModelError(f"{name} must be a positive integer, got {value!r}")
        if self.num_pca_comps > 45:
            raise BodyModelError(f"num_pca_comps must be at most 45, got {self.num_pca_comps}")


@dataclass(frozen=True, eq=False)
class BodyModel:
    """A loaded ``smplx`` model (``module``) with what the pipeline needs to know about it."""

    config: BodyModelConfig
    path: Path
    module: Any = field(repr=False)  # smplx.SMPL / SMPLH / SMPLX, in eval mode, CPU
    parents: tuple[int, ...]
    num_betas: int

    @property
    def model_type(self) -> str:
        return self.config.model_type

    @property
    def num_joints(self) -> int:
        return len(self.parents)

    @property
    def provenance(self) -> str:
        """One line for clip records: which model file and settings produced the joints."""
        import smplx

        version = getattr(smplx, "__version__", None) or _dist_version("smplx")
        return (f"{self.model_type} body model {self.path.name} (gender {self.config.gender}, "
                f"{self.num_betas} betas, flat_hand_mean={self.config.flat_hand_mean}), "
                f"smplx {version}")


def _dist_version(name: str) -> str:
    try:
        from importlib.metadata import version

        return version(name)
    except Exception:  # noqa: BLE001 - a version string is informative only
        return "unknown"


# ------------------------------------------------------------------------------------------------
# Loading
# ------------------------------------------------------------------------------------------------


def _candidate_files(config: BodyModelConfig) -> list[Path]:
    root = Path(config.path)
    if not root.is_dir():
        return [root]
    prefix = _FILE_PREFIX[config.model_type]
    names = [f"{prefix}_{config.gender.upper()}.{ext}" for ext in ("npz", "pkl")]
    out = [root / n for n in names] + [root / config.model_type / n for n in names]
    if config.model_type == "smplh":  # AMASS / human_body_prior layout
        out += [root / config.gender / "model.npz", root / "smplh" / config.gender / "model.npz"]
    return out


def _resolve_file(config: BodyModelConfig) -> Path:
    candidates = _candidate_files(config)
    for path in candidates:
        if path.is_file():
            return path
    if len(candidates) == 1:
        raise BodyModelFileNotFound(f"{config.model_type} model file {candidates[0]} does not exist")
    tried = ", ".join(str(p) for p in candidates)
    raise BodyModelFileNotFound(
        f"no {config.model_type} model file for gender {config.gender} in {config.path} (tried {tried})")


# What smplx 0.1.28 reads from a model (SMPL: the first seven; SMPL-H adds the hand PCA arrays,
# SMPL-X the landmarks). Nothing else in a model file is read (.npz) or kept (.pkl).
_MODEL_KEYS = ("v_template", "f", "J_regressor", "weights", "kintree_table", "shapedirs", "posedirs",
               "hands_componentsl", "hands_componentsr", "hands_meanl", "hands_meanr",
               "lmk_faces_idx", "lmk_bary_coords")
# Foreign classes the official pickles contain, rebuilt from their pickled state by
# _rebuild_stand_in (never imported): chumpy arrays (every chumpy class is accepted as an inert
# record; only those below can be turned into arrays) and scipy.sparse CSC matrices (J_regressor;
# module scipy.sparse.csc in the Python 2 files, scipy.sparse._csc in newer ones).
_CSC_NAMES = frozenset(f"{m}.csc_matrix" for m in ("scipy.sparse", "scipy.sparse.csc", "scipy.sparse._csc"))
_MODEL_STAND_INS = frozenset({"chumpy.*"}) | _CSC_NAMES
_MAX_DENSE_ELEMENTS = 1 << 27  # cap on a densified sparse matrix (SMPL-X J_regressor: 55 x 10475)
_MAX_STAND_IN_DEPTH = 16


class _NotRebuildable(Exception):
    """A stand-in (chumpy / scipy object) in a model pickle that cannot be turned into an array."""


def _numeric(value: Any, what: str) -> np.ndarray:
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "biuf":
        raise _NotRebuildable(f"{what} is not a numeric array ({type(value).__name__})")
    return value


def _int_tuple(value: Any, what: str) -> tuple[int, ...]:
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return (int(value),)
    if not isinstance(value, (tuple, list)) or not all(
            isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in value):
        raise _NotRebuildable(f"{what} is not a tuple of integers ({value!r:.60})")
    return tuple(int(v) for v in value)


def _dense_from_csc(state: dict) -> np.ndarray:
    """The dense matrix of a pickled scipy CSC matrix's state (data, indices, indptr, _shape)."""
    shape = _int_tuple(state.get("_shape", state.get("shape")), "its shape")
    data = _numeric(state.get("data"), "its data")
    indices = _numeric(state.get("indices"), "its indices")
    indptr = _numeric(state.get("indptr"), "its indptr")
    if len(shape) != 2 or min(shape) < 0 or shape[0] * shape[1] > _MAX_DENSE_ELEMENTS:
        raise _NotRebuildable(f"shape {shape} is not a plausible 2-D model matrix")
    n_rows, n_cols = shape
    if data.ndim != 1 or indices.shape != data.shape or indptr.shape != (n_cols + 1,) \
            or indices.dtype.kind not in "iu" or indptr.dtype.kind not in "iu":
        raise _NotRebuildable("data / indices / indptr do not form a CSC matrix")
    counts = np.diff(indptr.astype(np.int64))
    if indptr[0] != 0 or indptr[-1] != data.size or (counts < 0).any() \
            or (data.size and (indices.min() < 0 or indices.max() >= n_rows)):
        raise _NotRebuildable("indptr / indices are out of range")
    out = np.zeros(shape, dtype=np.result_type(data.dtype, np.float64))
    cols = np.repeat(np.arange(n_cols), counts)
    np.add.at(out, (indices.astype(np.int64), cols), data)  # duplicates add up, as in scipy
    return out


def _rebuild_stand_in(value: Any, depth: int = 0) -> Any:
    """``value`` with a chumpy / scipy stand-in replaced by the numpy array it stands for."""
    if not isinstance(value, StandIn):
        return value
    name = value.global_name
    if depth > _MAX_STAND_IN_DEPTH:
        raise _NotRebuildable(f"{name} objects nested too deeply")
    state = value.state
    if not isinstance(state, dict):
        raise _NotRebuildable(f"{name} object without a state dict")
    try:
        if name in _CSC_NAMES:
            return _dense_from_csc(state)
        if name == "chumpy.ch.Ch":  # a leaf chumpy array: its value is the 'x' term
            return np.asarray(_numeric(_rebuild_stand_in(state.get("x"), depth + 1), f"{name}.x"))
        if name in ("chumpy.reordering.Select", "chumpy.reordering.transpose", "chumpy.reordering.Reshape"):
            a = _numeric(np.asarray(_rebuild_stand_in(state.get("a"), depth + 1)), f"{name}.a")
            if name.endswith("Select"):  # a.ravel()[idxs], reshaped to preferred_shape if given
                idxs = _numeric(np.asarray(state.get("idxs")), f"{name}.idxs")
                if idxs.dtype.kind not in "iu" or (idxs.size and (idxs.min() < 0 or idxs.max() >= a.size)):
                    raise _NotRebuildable(f"{name}.idxs are not indices into its array")
                out = a.ravel()[idxs.astype(np.int64)]
                if "preferred_shape" in state:
                    out = out.reshape(_int_tuple(state["preferred_shape"], f"{name}.preferred_shape"))
                return out
            if name.endswith("transpose"):  # C order, as chumpy's transpose returns it
                axes = state.get("axes")
                return np.ascontiguousarray(
                    np.transpose(a, None if axes is None else _int_tuple(axes, f"{name}.axes")))
            return a.reshape(_int_tuple(state.get("newshape"), f"{name}.newshape"))
    except _NotRebuildable:
        raise
    except (ValueError, TypeError, IndexError) as exc:
        raise _NotRebuildable(f"{name}: {exc}") from None
    raise _NotRebuildable(f"unsupported {name} object (a computed chumpy expression)")


def _read_pickle_model(path: Path) -> dict[str, Any]:
    try:
        raw = load_pickle(path, stand_ins=_MODEL_STAND_INS)
    except UnsafePickleError as exc:
        raise BodyModelError(
            f"{path}: refused to load the model file: it asks to unpickle {exc.global_name!r}, which no "
            "body model needs (only numpy arrays, plain containers, chumpy arrays and scipy CSC "
            "matrices are rebuilt); nothing in it was run") from None
    except ReaderError as exc:
        raise BodyModelError(f"{path}: cannot read model file (truncated or corrupt?): "
                             f"{_reason(exc, path)}") from None
    if not isinstance(raw, dict):
        stand_in = isinstance(raw, StandIn) or (isinstance(raw, type) and issubclass(raw, StandIn))
        what = raw.global_name if stand_in else type(raw).__name__
        raise BodyModelError(f"{path}: expected a pickled dict of model arrays, got {what}")
    data = {}
    for key in _MODEL_KEYS:
        if key not in raw:
            continue
        try:
            data[key] = _rebuild_stand_in(raw[key])
        except _NotRebuildable as exc:
            raise BodyModelError(
                f"{path}: model key {key!r} cannot be read without chumpy: {exc}; convert the file "
                "to plain numpy arrays (smplx's tools/clean_ch.py, in an environment you trust)") from None
    return data


def _reason(exc: Exception, path: Path) -> str:
    text = str(exc)
    prefix = f"{path}: "
    return text[len(prefix):] if text.startswith(prefix) else text


def _read_model_file(path: Path) -> dict[str, np.ndarray]:
    """The model arrays smplx uses (``_MODEL_KEYS`` present in the file), read without running
    anything from it; every failure is a BodyModelError naming the file (and the key).

    ``.pkl``: the restricted unpickler, with chumpy arrays and scipy CSC matrices rebuilt as
    numpy arrays. ``.npz``: ``allow_pickle=False``, and only those keys are read, so a pickled
    object array elsewhere in the archive (SMPL-X's ``joint2num``/``part2num``) is never opened.
    """
    suffix = path.suffix.lower()
    if suffix not in (".pkl", ".npz"):
        raise BodyModelError(f"{path}: unsupported model file type {suffix or '(none)'!r}; "
                             "expected .pkl or .npz")
    if suffix == ".pkl":
        data = _read_pickle_model(path)
    else:
        try:
            data = load_array(path, keys=_MODEL_KEYS)
        except PickledArrayError as exc:
            raise BodyModelError(f"{path}: model key {exc.key!r} is a pickled object array; refused "
                                 "(model arrays are read with allow_pickle=False)") from None
        except ReaderError as exc:
            raise BodyModelError(f"{path}: cannot read model file (truncated or corrupt?): "
                                 f"{_reason(exc, path)}") from None
        if not isinstance(data, dict):
            raise BodyModelError(f"{path}: expected an .npz archive of model arrays, got a single .npy array")
    for key, value in data.items():
        if not isinstance(value, np.ndarray) or value.dtype.kind not in "biuf":
            what = f"{value.dtype} array" if isinstance(value, np.ndarray) else type(value).__name__
            raise BodyModelError(f"{path}: model key {key!r} must be a numeric array, got {what}")
    return data


def _shape(value: Any) -> tuple[int, ...] | None:
    shape = getattr(value, "shape", None)
    return tuple(int(s) for s in shape) if shape is not None else None


def _dense(value: Any) -> np.ndarray:
    if hasattr(value, "toarray"):  # scipy.sparse
        return np.asarray(value.toarray())
    return np.asarray(value)


def _check_model_arrays(data: dict[str, Any], path: Path, config: BodyModelConfig) -> None:
    """Raise a BodyModelError naming the file and the offending key unless the arrays fit."""
    kind = config.model_type
    parents = MODEL_PARENTS[kind]
    n_joints = len(parents)
    required = ["v_template", "f", "J_regressor", "weights", "kintree_table", "shapedirs", "posedirs"]
    if kind == "smplx":
        required += ["hands_componentsl", "hands_componentsr", "hands_meanl", "hands_meanr",
                     "lmk_faces_idx", "lmk_bary_coords"]
    elif kind == "smplh" and config.use_pca:
        required += ["hands_componentsl", "hands_componentsr", "hands_meanl", "hands_meanr"]
    missing = [k for k in required if k not in data]
    if missing:
        hint = ""
        if kind == "smplh" and any(k.startswith("hands_") for k in missing):
            hint = " (AMASS's SMPL+H model.npz has no hand PCA arrays: use use_pca=False)"
        raise BodyModelError(f"{path}: not a {kind} model file: missing {', '.join(missing)}{hint}")

    def fail(key: str, why: str) -> None:
        raise BodyModelError(f"{path}: {kind} model key {key!r} {why}")

    v_shape = _shape(data["v_template"])
    if v_shape is None or len(v_shape) != 2 or v_shape[1] != 3 or v_shape[0] < 1:
        fail("v_template", f"must be (V, 3), got {v_shape}")
    n_verts = v_shape[0]
    expect = {
        "J_regressor": (n_joints, n_verts),
        "weights": (n_verts, n_joints),
        "kintree_table": (2, n_joints),
        "posedirs": (n_verts, 3, 9 * (n_joints - 1)),
    }
    for key, want in expect.items():
        got = _shape(data[key])
        if got != want:
            extra = ""
            if key in ("J_regressor", "kintree_table") and got and len(got) == 2:
                joints = got[0] if key == "J_regressor" else got[1]
                extra = f" ({joints} joints; a {kind} model has {n_joints})"
            fail(key, f"must be {want}, got {got}{extra}")
    sd = _shape(data["shapedirs"])
    if sd is None or len(sd) != 3 or sd[:2] != (n_verts, 3) or sd[2] < 1:
        fail("shapedirs", f"must be ({n_verts}, 3, S), got {sd}")
    n_shape = sd[2]
    if kind == "smplx":
        if n_shape < 20:
            fail("shapedirs", f"has {n_shape} columns; SMPL-X needs at least 10 shape + 10 expression")
        n_shape = 300 if n_shape >= 400 else 10
    if config.num_betas > n_shape:
        fail("shapedirs", f"has {n_shape} shape directions, fewer than num_betas={config.num_betas}")
    faces = np.asarray(data["f"])
    if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        fail("f", f"must be an integer (F, 3) array, got {faces.dtype} {faces.shape}")
    if faces.size and (faces.min() < 0 or faces.max() >= n_verts):
        fail("f", f"indexes vertices outside 0..{n_verts - 1}")
    file_parents = np.asarray(data["kintree_table"])[0].astype(np.int64)
    wrong = [j for j in range(1, n_joints) if file_parents[j] != parents[j]]
    if wrong:
        j = wrong[0]
        fail("kintree_table", f"does not describe the {kind} tree: joint {j} has parent "
             f"{file_parents[j]}, expected {parents[j]} ({len(wrong)} joints differ)")
    for key in ("v_template", "weights", "shapedirs", "posedirs"):
        arr = np.asarray(data[key])
        if not np.issubdtype(arr.dtype, np.number) or not np.isfinite(arr).all():
            fail(key, "contains non-numeric, NaN or infinite values")
    if not np.isfinite(_dense(data["J_regressor"])).all():
        fail("J_regressor", "contains NaN or infinite values")
    for side in "lr":
        comp_key, mean_key = f"hands_components{side}", f"hands_mean{side}"
        if comp_key in data:
            comp = _shape(data[comp_key])
            if comp is None or len(comp) != 2 or comp[1] != 3 * _HAND_JOINTS:
                fail(comp_key, f"must be (N, 45), got {comp}")
            if config.use_pca and comp[0] < config.num_pca_comps:
                fail(comp_key, f"has {comp[0]} components, fewer than num_pca_comps={config.num_pca_comps}")
        if mean_key in data and _shape(data[mean_key]) != (3 * _HAND_JOINTS,):
            fail(mean_key, f"must be (45,), got {_shape(data[mean_key])}")
    if kind == "smplx":
        lmk = np.asarray(data["lmk_faces_idx"])
        if lmk.ndim != 1 or (lmk.size and (lmk.min() < 0 or lmk.max() >= faces.shape[0])):
            fail("lmk_faces_idx", f"must be (L,) face indices below {faces.shape[0]}")
        if _shape(data["lmk_bary_coords"]) != (lmk.shape[0], 3):
            fail("lmk_bary_coords", f"must be ({lmk.shape[0]}, 3), got {_shape(data['lmk_bary_coords'])}")


class _Struct:
    """Attribute access to a dict of model arrays (what smplx's data_struct argument expects)."""

    def __init__(self, data: dict[str, Any]):
        self.__dict__.update(data)


# Handed to smplx as model_path where it gets a data_struct: it never opens it (and an smplx that
# tried would fail on the missing file rather than read the user's model file itself).
_NO_MODEL_PATH = os.path.join(os.sep, "nonexistent", "motionpipe-model-arrays-given")


def _build_smplx_module(smplx: Any, model_type: str, data: dict[str, np.ndarray], kwargs: dict) -> Any:
    """The smplx module built from already-read, checked arrays; smplx never sees the user's file.

    SMPL and SMPL-H take the arrays as ``data_struct``. smplx 0.1.28's SMPLX has no such argument
    and always loads a file (``np.load(..., allow_pickle=True)`` for .npz), so it gets a private
    temporary ``.npz`` holding only these numeric arrays: there is nothing in it to unpickle.
    """
    if model_type == "smpl":
        return smplx.SMPL(_NO_MODEL_PATH, data_struct=_Struct(data), **kwargs)
    if model_type == "smplh":
        if "hands_componentsl" not in data:  # AMASS model.npz: axis-angle hands only
            data = dict(data)
            for side in "lr":
                data[f"hands_components{side}"] = np.eye(3 * _HAND_JOINTS)
                data[f"hands_mean{side}"] = np.zeros(3 * _HAND_JOINTS)
        return smplx.SMPLH(_NO_MODEL_PATH, data_struct=_Struct(data), ext="npz", **kwargs)
    if any(value.dtype.hasobject for value in data.values()):  # _read_model_file guarantees this
        raise BodyModelError("internal error: object arrays reached the SMPL-X copy")
    with tempfile.TemporaryDirectory(prefix="motionpipe-smplx-") as tmp:  # mode 0700
        copy = os.path.join(tmp, "SMPLX_ARRAYS.npz")
        np.savez(copy, **data)
        return smplx.SMPLX(copy, ext="npz", use_face_contour=False, **kwargs)


def load_body_model(config: BodyModelConfig) -> BodyModel:
    """Check the model file ``config`` points at and build the ``smplx`` model from it.

    CPU, eval mode, ``config.dtype``. Raises :class:`BodyModelFileNotFound` when no file exists
    and :class:`BodyModelError` (naming the file and the reason) when it cannot be read, is not a
    model of ``config.model_type``, or does not support ``config.num_betas``.
    """
    import torch

    try:
        import smplx
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise BodyModelError("the smplx package is not installed (pip install smplx==0.1.28)") from exc

    path = _resolve_file(config)
    data = _read_model_file(path)
    _check_model_arrays(data, path, config)
    dtype = torch.float32 if config.dtype == "float32" else torch.float64
    kwargs = dict(gender=config.gender, num_betas=config.num_betas, dtype=dtype, batch_size=1)
    if config.model_type != "smpl":
        kwargs.update(use_pca=config.use_pca, num_pca_comps=config.num_pca_comps,
                      flat_hand_mean=config.flat_hand_mean)
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured):  # smplx prints its shape-space warnings
            module = _build_smplx_module(smplx, config.model_type, data, kwargs)
    except Exception as exc:  # noqa: BLE001 - report which file smplx choked on
        raise BodyModelError(f"{path}: smplx could not build a {config.model_type} model: "
                             f"{type(exc).__name__}: {exc}") from exc
    for line in captured.getvalue().splitlines():
        if line.strip():
            log.debug("smplx: %s", line.strip())
    if module.num_betas < config.num_betas:
        raise BodyModelError(
            f"{path}: smplx {_dist_version('smplx')} exposes only {module.num_betas} betas for this "
            f"model (its shapedirs has {np.asarray(data['shapedirs']).shape[-1]} columns), fewer "
            f"than num_betas={config.num_betas}; use num_betas={module.num_betas}")
    # Vertex-picked keypoints index the full-resolution meshes and are not returned: switch off.
    module.vertex_joint_selector.extra_joints_idxs = torch.zeros(0, dtype=torch.long)
    module.eval()
    for param in module.parameters():
        param.requires_grad_(False)
    return BodyModel(config=config, path=path, module=module, parents=MODEL_PARENTS[config.model_type],
                     num_betas=int(module.num_betas))


# ------------------------------------------------------------------------------------------------
# Running the model
# ------------------------------------------------------------------------------------------------


def _frames_array(value: Any, name: str, n_frames: int | None, width: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 3 and arr.shape[-1] == 3 and arr.shape[1] * 3 == width:
        arr = arr.reshape(arr.shape[0], width)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise BodyModelError(f"{name} must be (T, {width}), got {arr.shape}")
    if n_frames is not None and arr.shape[0] != n_frames:
        raise BodyModelError(f"{name} has {arr.shape[0]} frames, global_orient has {n_frames}")
    if not np.isfinite(arr).all():
        raise BodyModelError(f"{name} contains NaN or infinite values")
    return arr


def _betas_array(betas: Any, num_betas: int, n_frames: int) -> np.ndarray:
    """(T, num_betas): one shape vector for the clip (B,) or one per frame (T, B); B <= num_betas
    is zero-padded (the missing coefficients are 0); more coefficients than the model has is an
    error, so that dropping AMASS's betas 10-15 is the caller's visible choice."""
    if betas is None:
        return np.zeros((n_frames, num_betas))
    arr = np.asarray(betas, dtype=np.float64)
    if arr.ndim == 1:
        arr = np.broadcast_to(arr, (n_frames, arr.shape[0]))
    if arr.ndim != 2 or arr.shape[0] != n_frames:
        raise BodyModelError(f"betas must be (B,) or (T={n_frames}, B), got {np.shape(betas)}")
    if arr.shape[1] > num_betas:
        raise BodyModelError(f"betas has {arr.shape[1]} coefficients but the model uses {num_betas}; "
                             f"pass betas[..., :{num_betas}] to drop the rest explicitly")
    if not np.isfinite(arr).all():
        raise BodyModelError("betas contains NaN or infinite values")
    out = np.zeros((n_frames, num_betas))
    out[:, :arr.shape[1]] = arr
    return out


def _module_info(model: Any) -> tuple[Any, str, int, int, int]:
    """(module, model_type, num_joints, num_betas, chunk) for a BodyModel or a bare smplx module."""
    if isinstance(model, BodyModel):
        return model.module, model.model_type, model.num_joints, model.num_betas, model.config.chunk_frames
    import smplx

    if isinstance(model, smplx.SMPLX):
        kind = "smplx"
    elif isinstance(model, smplx.SMPLH):
        kind = "smplh"
    elif isinstance(model, smplx.SMPL):
        kind = "smpl"
    else:
        raise BodyModelError(f"expected a BodyModel or an smplx SMPL/SMPLH/SMPLX module, got {type(model).__name__}")
    return model, kind, len(MODEL_PARENTS[kind]), int(model.num_betas), 256


def joints_from_pose(model: BodyModel | Any, global_orient, body_pose, betas=None, transl=None, *,
                     left_hand_pose=None, right_hand_pose=None, jaw_pose=None, leye_pose=None,
                     reye_pose=None, expression=None) -> np.ndarray:
    """Joint positions (T, J, 3) of the model's kinematic tree for a clip of T frames.

    Axis-angle inputs: ``global_orient`` (T, 3); ``body_pose`` (T, 3n) or (T, n, 3) with n = 23
    for SMPL and 21 for SMPL-H/SMPL-X; ``betas`` (B,) for the clip or (T, B) per frame (None =
    zeros); ``transl`` (T, 3) (None = zeros). SMPL-H/SMPL-X only: ``left_hand_pose`` and
    ``right_hand_pose`` (T, 45) axis-angle (or (T, num_pca_comps) with ``use_pca``); SMPL-X
    only: ``jaw_pose``, ``leye_pose``, ``reye_pose`` (T, 3) and ``expression`` (T, E). Omitted
    optional poses are zeros. Runs the real smplx forward pass (pose blend shapes and skinning
    included) in chunks of ``config.chunk_frames`` frames, without gradients. J = 24 / 52 / 55;
    the result has the model's dtype.
    """
    import torch

    module, kind, n_joints, num_betas, chunk = _module_info(model)
    dtype = module.shapedirs.dtype
    go = _frames_array(global_orient, "global_orient", None, 3)
    n_frames = go.shape[0]
    n_body = _BODY_POSE_JOINTS[kind]
    inputs = {
        "global_orient": go,
        "body_pose": _frames_array(body_pose, "body_pose", n_frames, 3 * n_body),
        "betas": _betas_array(betas, num_betas, n_frames),
        "transl": (np.zeros((n_frames, 3)) if transl is None
                   else _frames_array(transl, "transl", n_frames, 3)),
    }
    optional = {"left_hand_pose": left_hand_pose, "right_hand_pose": right_hand_pose,
                "jaw_pose": jaw_pose, "leye_pose": leye_pose, "reye_pose": reye_pose,
                "expression": expression}
    allowed = {"smpl": (), "smplh": ("left_hand_pose", "right_hand_pose"),
               "smplx": tuple(optional)}[kind]
    for name, value in optional.items():
        if value is not None and name not in allowed:
            raise BodyModelError(f"{name} was given but a {kind} model has no such input")
    if kind != "smpl":
        hand_width = module.num_pca_comps if module.use_pca else 3 * _HAND_JOINTS
        widths = {"left_hand_pose": hand_width, "right_hand_pose": hand_width}
        if kind == "smplx":
            widths.update(jaw_pose=3, leye_pose=3, reye_pose=3,
                          expression=int(module.num_expression_coeffs))
        for name, width in widths.items():
            value = optional[name]
            inputs[name] = (np.zeros((n_frames, width)) if value is None
                            else _frames_array(value, name, n_frames, width))

    out = np.empty((n_frames, n_joints, 3), dtype=np.float32 if dtype == torch.float32 else np.float64)
    with torch.no_grad():
        for start in range(0, n_frames, chunk):
            stop = min(start + chunk, n_frames)
            batch = {k: torch.as_tensor(v[start:stop], dtype=dtype) for k, v in inputs.items()}
            result = module(return_verts=False, **batch)
            out[start:stop] = result.joints[:, :n_joints].cpu().numpy()
    return out


def rest_joints(model: BodyModel | Any, betas=None) -> np.ndarray:
    """The shaped rest skeleton (J, 3): ``J_regressor @ (v_template + shapedirs . betas)``.

    No pose blend shapes and no hand mean: joint positions of the zero pose, which is what DSAG's
    ``mean_pose`` is. ``betas`` (B,) with B <= the model's num_betas (zero-padded); None = zeros.
    """
    import torch

    module, _, n_joints, num_betas, _ = _module_info(model)
    b = _betas_array(betas, num_betas, 1)
    with torch.no_grad():
        shaped = module.v_template + torch.einsum(
            "l,vkl->vk", torch.as_tensor(b[0], dtype=module.shapedirs.dtype), module.shapedirs)
        joints = module.J_regressor @ shaped
    return joints[:n_joints].cpu().numpy()


# ------------------------------------------------------------------------------------------------
# Default rest skeleton (no body model)
# ------------------------------------------------------------------------------------------------
#
# Segment ratios: Winter, D. A. (2009). Biomechanics and Motor Control of Human Movement, 4th ed.,
# Wiley, ch. 4 "Anthropometry", Fig. 4.1 (segment lengths as fractions of body height H), which
# reproduces Drillis, R. & Contini, R. (1966). Body Segment Parameters. Report 1166-03, School of
# Engineering and Science, New York University. Heights are above the floor, standing upright.

DEFAULT_STATURE = 1.70
DEFAULT_REST_PROVENANCE = "default rest skeleton (Winter 2009 segment ratios, stature 1.70 m), no body model"

_W_EYE_HEIGHT = 0.936
_W_CHIN_HEIGHT = 0.870
_W_SHOULDER_HEIGHT = 0.818
_W_CHEST_HEIGHT = 0.720
_W_HIP_HEIGHT = 0.530       # greater trochanter, taken as the hip joint centre height
_W_KNEE_HEIGHT = 0.285
_W_ANKLE_HEIGHT = 0.039
_W_SHOULDER_WIDTH = 0.259
_W_HIP_WIDTH = 0.191
_W_UPPER_ARM = 0.186
_W_FOREARM = 0.146
_W_HAND = 0.108
_W_FOOT_LENGTH = 0.152
# (Thigh 0.245 and shank 0.246 are the hip-knee and knee-ankle height differences above.)

# Where the figure gives no number, these are our own placement choices (not from Winter):
_PELVIS_ABOVE_HIPS = 0.05           # SMPL's pelvis joint sits above the hip joint centres
_HIP_JOINT_X = _W_HIP_WIDTH / 4     # hip joint centres halfway between mid-line and hip surface
_SHOULDER_JOINT_X = 0.8 * _W_SHOULDER_WIDTH / 2   # joint centres medial of the acromion edge
_COLLAR_X_FRACTION = 0.4            # collar joints at 40% of the shoulder joint's lateral offset
_COLLAR_HEIGHT_FRACTION = 0.8       # ... and 80% of the way from chest to shoulder height
_SPINE1_FRACTION, _SPINE2_FRACTION = 0.35, 0.80   # of the pelvis-to-chest height (spine3 = chest)
_HEAD_JOINT_HEIGHT = (_W_CHIN_HEIGHT + _W_EYE_HEIGHT) / 2   # head joint between chin and eyes
_NECK_HEIGHT = (_W_SHOULDER_HEIGHT + _W_CHIN_HEIGHT) / 2
_FOOT_JOINT_FORWARD = 0.5 * _W_FOOT_LENGTH   # ankle a quarter foot from the heel, ball at 3/4
_FOOT_JOINT_HEIGHT = _W_ANKLE_HEIGHT / 3
_HAND_JOINT = 0.5 * _W_HAND                   # SMPL's hand joint is mid-hand

# Head joint to the top of the head (vertex), as a fraction of stature: for checks and estimates.
WINTER_HEAD_JOINT_TO_VERTEX = 1.0 - _HEAD_JOINT_HEIGHT


def default_rest_provenance(stature: float = DEFAULT_STATURE) -> str:
    """The provenance line for clips built on :func:`default_rest_offsets` at ``stature``."""
    if abs(stature - DEFAULT_STATURE) < 5e-4:
        return DEFAULT_REST_PROVENANCE
    return f"default rest skeleton (Winter 2009 segment ratios, stature {stature:.2f} m), no body model"


def _smpl24_rest_positions(h: float) -> np.ndarray:
    """Absolute T-pose joint positions (24, 3), floor at y = 0, mid-line at x = z = 0."""
    pos = np.zeros((24, 3))
    pelvis_y = (_W_HIP_HEIGHT + _PELVIS_ABOVE_HIPS) * h
    chest_y = _W_CHEST_HEIGHT * h
    shoulder_y = _W_SHOULDER_HEIGHT * h
    pos[0] = (0.0, pelvis_y, 0.0)
    pos[3] = (0.0, pelvis_y + _SPINE1_FRACTION * (chest_y - pelvis_y), 0.0)
    pos[6] = (0.0, pelvis_y + _SPINE2_FRACTION * (chest_y - pelvis_y), 0.0)
    pos[9] = (0.0, chest_y, 0.0)
    pos[12] = (0.0, _NECK_HEIGHT * h, 0.0)
    pos[15] = (0.0, _HEAD_JOINT_HEIGHT * h, 0.0)
    collar_y = chest_y + _COLLAR_HEIGHT_FRACTION * (shoulder_y - chest_y)
    for side, (hip, knee, ankle, foot, collar, shoulder, elbow, wrist, hand) in (
            (+1.0, (1, 4, 7, 10, 13, 16, 18, 20, 22)), (-1.0, (2, 5, 8, 11, 14, 17, 19, 21, 23))):
        leg_x = side * _HIP_JOINT_X * h
        pos[hip] = (leg_x, _W_HIP_HEIGHT * h, 0.0)
        pos[knee] = (leg_x, _W_KNEE_HEIGHT * h, 0.0)
        pos[ankle] = (leg_x, _W_ANKLE_HEIGHT * h, 0.0)
        pos[foot] = (leg_x, _FOOT_JOINT_HEIGHT * h, _FOOT_JOINT_FORWARD * h)
        arm_x = _SHOULDER_JOINT_X * h
        pos[collar] = (side * _COLLAR_X_FRACTION * arm_x, collar_y, 0.0)
        pos[shoulder] = (side * arm_x, shoulder_y, 0.0)
        pos[elbow] = (side * (arm_x + _W_UPPER_ARM * h), shoulder_y, 0.0)
        pos[wrist] = (side * (arm_x + (_W_UPPER_ARM + _W_FOREARM) * h), shoulder_y, 0.0)
        pos[hand] = (side * (arm_x + (_W_UPPER_ARM + _W_FOREARM) * h + _HAND_JOINT * h), shoulder_y, 0.0)
    return pos


# SMPL-H / SMPL-X hands and face (schemas/skeletons.py names, sources.md §6.2-6.3). Winter gives
# only the whole hand length (0.108 H, wrist to middle fingertip); every number below is OUR OWN
# placement choice, in fractions of that hand length L, meant to be plausible rather than measured.
# The rest hand is flat, palm down, fingers straight along the arm (T-pose): for the left hand
# +x runs from the wrist to the fingertips and the thumb side faces forward (+z); the right hand
# is its mirror image (x negated). Per finger: knuckle (joint 1, MCP) distance from the wrist
# along the arm, its forward offset (z), then the proximal (joint 1 -> 2) and middle (2 -> 3)
# phalanx lengths; the distal phalanx (3 -> tip) has no joint. Middle finger: 0.52 + 0.23 + 0.14
# to the last joint, about 0.11 L of distal phalanx left to reach the tip at 1.0 L.
_FINGERS = ("index", "middle", "pinky", "ring")  # SMPL-H order; the thumb comes last
_FINGER_KNUCKLE = {"index": 0.50, "middle": 0.52, "pinky": 0.45, "ring": 0.49}
_FINGER_FORWARD = {"index": 0.135, "middle": 0.045, "pinky": -0.135, "ring": -0.045}
_FINGER_PHALANGES = {"index": (0.21, 0.12), "middle": (0.23, 0.14), "pinky": (0.17, 0.10),
                     "ring": (0.21, 0.13)}
# Thumb: joint 1 (carpometacarpal) near the wrist on the palm side, then the metacarpal and the
# proximal phalanx, pointing forward-out at 45 and 30 degrees from the arm axis (our choice).
_THUMB_BASE = (0.10, -0.04, 0.10)   # (along the arm, up, forward) in L
_THUMB_SEGMENTS = ((0.22, 45.0), (0.15, 30.0))  # (length in L, angle from the arm axis, degrees)
# SMPL-X face joints, children of the head joint (OUR choice): the jaw (temporomandibular joint)
# 0.020 H below and 0.010 H in front of the head joint; the eyes at Winter's eye height, 0.045 H
# in front of the head joint and 0.0185 H to each side (half of a 63 mm interpupillary distance
# at 1.70 m, a typical adult value).
_JAW_BELOW_HEAD, _JAW_FORWARD = 0.020, 0.010
_EYE_FORWARD, _EYE_HALF_SPACING = 0.045, 0.0185
_DEFAULT_SKELETONS = ("smpl24", "smplh52", "smplx55")


def _hand_rest_positions(h: float, wrist: np.ndarray, side: float) -> np.ndarray:
    """(15, 3) finger joints of one hand in SMPL-H order (index, middle, pinky, ring, thumb; 1-3
    each) for the wrist at ``wrist``; ``side`` +1 is the left hand (fingers along +x), -1 the right."""
    hand = _W_HAND * h
    out = np.zeros((15, 3))
    for f, finger in enumerate(_FINGERS):
        along = _FINGER_KNUCKLE[finger]
        forward = _FINGER_FORWARD[finger]
        proximal, middle = _FINGER_PHALANGES[finger]
        for k, reach in enumerate((along, along + proximal, along + proximal + middle)):
            out[3 * f + k] = (side * reach * hand, 0.0, forward * hand)
    joint = np.array(_THUMB_BASE) * hand
    out[12] = (side * joint[0], joint[1], joint[2])
    for k, (length, angle) in enumerate(_THUMB_SEGMENTS, start=1):
        rad = np.deg2rad(angle)
        joint = joint + length * hand * np.array([np.cos(rad), 0.0, np.sin(rad)])
        out[12 + k] = (side * joint[0], joint[1], joint[2])
    return out + wrist


def _rest_positions(skeleton: str, h: float) -> np.ndarray:
    """Absolute T-pose joint positions (J, 3) of ``skeleton``: SMPL-24's body joints 0-21, then
    (SMPL-X) jaw and eyes, then the left and right hands (SMPL-H / SMPL-X)."""
    body = _smpl24_rest_positions(h)
    if skeleton == "smpl24":
        return body
    parts = [body[:22]]
    if skeleton == "smplx55":
        head = body[15]
        eye_y = _W_EYE_HEIGHT * h
        parts.append(np.array([
            (0.0, head[1] - _JAW_BELOW_HEAD * h, _JAW_FORWARD * h),
            (+_EYE_HALF_SPACING * h, eye_y, _EYE_FORWARD * h),
            (-_EYE_HALF_SPACING * h, eye_y, _EYE_FORWARD * h)]))
    parts.append(_hand_rest_positions(h, body[20], +1.0))
    parts.append(_hand_rest_positions(h, body[21], -1.0))
    return np.concatenate(parts)


def _check_default_args(skeleton: str, stature: float) -> float:
    if skeleton not in _DEFAULT_SKELETONS:
        raise ValueError(f"no default rest skeleton for {skeleton!r}; defined: {', '.join(_DEFAULT_SKELETONS)}")
    stature = float(stature)
    if not np.isfinite(stature) or not 0.3 <= stature <= 2.8:
        raise ValueError(f"stature must be a height in metres between 0.3 and 2.8, got {stature!r}")
    return stature


def _default_parents(skeleton: str) -> tuple[int, ...]:
    return {"smpl24": SMPL24_PARENTS, "smplh52": SMPLH52_PARENTS, "smplx55": SMPLX55_PARENTS}[skeleton]


def default_rest_offsets(skeleton: str = "smpl24", stature: float = DEFAULT_STATURE) -> np.ndarray:
    """Rest-pose joint offsets (J, 3) in metres for the SMPL (24), SMPL-H (52, ``"smplh52"``) or
    SMPL-X (55, ``"smplx55"``) tree, without a body model.

    ``offsets[j]`` is joint j's rest position minus its parent's (the tree of
    ``schemas.skeletons``); the root's offset is its rest position, the pelvis above the floor
    point (0, 0, 0), so that identity-rotation forward kinematics stands the skeleton on the floor
    (the convention of ``stages.geometry.kinematics``). Axes as in SMPL: y up, +z forward (the way the
    body faces), +x to the body's left; T-pose (arms horizontal along +-x, legs straight down,
    hands flat and palm down).

    Lengths scale linearly with ``stature`` from the segment ratios of Winter (2009, Fig. 4.1,
    after Drillis & Contini 1966): thigh 0.245 H, shank 0.246 H, upper arm 0.186 H, forearm
    0.146 H, hand 0.108 H, foot 0.152 H, shoulder width 0.259 H, hip width 0.191 H, and the
    standing heights of hip, knee, ankle, chest, shoulder, chin and eye. The placement of joints
    the figure does not locate (pelvis, spine, collars, joint centres inside the widths, every
    finger joint, the jaw and the eyes) is our own choice and is marked in the source. SMPL-H and
    SMPL-X share SMPL-24's body joints 0-21 exactly. Record :func:`default_rest_provenance` with
    clips that use it. The skeleton is exactly left/right symmetric.
    """
    h = _check_default_args(skeleton, stature)
    pos = _rest_positions(skeleton, h)
    parents = np.array(_default_parents(skeleton))
    offsets = pos - pos[np.maximum(parents, 0)]
    offsets[0] = pos[0]
    return offsets


def default_rest_joints(skeleton: str = "smpl24", stature: float = DEFAULT_STATURE) -> np.ndarray:
    """Absolute rest joint positions (J, 3) of :func:`default_rest_offsets` (floor at y = 0)."""
    offsets = default_rest_offsets(skeleton, stature)
    pos = np.zeros_like(offsets)
    for j, p in enumerate(_default_parents(skeleton)):  # parents precede children in all three trees
        pos[j] = offsets[j] if p < 0 else pos[p] + offsets[j]
    return pos


@functools.lru_cache(maxsize=8)
def cached_model(model_type: str, path: str, gender: str, digest: str, num_betas: int):
    """A loaded body model, kept per (type, file, gender, digest, betas) for the clips of a batch."""
    return load_body_model(BodyModelConfig(model_type, path, gender, num_betas))


def model_for(models: dict, model_type: str, gender: str, num_betas: int = 10):
    """The loaded model of ``model_type`` for ``gender`` (falling back to neutral), or None."""
    by_gender = models.get(model_type, {})
    info = by_gender.get(gender) or by_gender.get("neutral")
    if info is None:
        return None, None
    return cached_model(model_type, info["path"], gender if gender in by_gender else "neutral",
                         info["digest"], num_betas), info
