"""The official text-to-motion evaluator (EricGuo5513/text-to-motion, used by T2M-GPT), loaded from
the user's files so our numbers are comparable with published tables (humanml3d_t2mgpt.md §5.1, §5.7).

Files (nothing is downloaded):

* ``checkpoints/t2m/text_mot_match/model/finest.tar``: a ``torch.save`` dict with the state dicts
  ``text_encoder`` (``TextEncoderBiGRUCo``: ``pos_emb``, ``input_emb``, ``gru``, ``output_net.{0,1,3}``,
  ``hidden``), ``motion_encoder`` (``MotionEncoderBiGRUCo``: ``input_emb``, ``gru``, ``output_net``,
  ``hidden``) and ``movement_encoder`` (``MovementConvEncoder``: ``main.0``, ``main.3``, ``out_net``), plus
  ``epoch`` etc. Read with ``torch.load(weights_only=True)``. Sizes: word 300, POS 15, text hidden 512,
  motion hidden 1024, co-embedding 512 (fixed by T2M-GPT's ``evaluator_wrapper.py``); the movement
  encoder's hidden/latent sizes come from ``Comp_v6_KLD005/opt.txt`` there, so we read them from the
  weights' shapes (512/512 in text-to-motion's defaults).
* ``glove/our_vab_data.npy`` (N, 300) vectors, ``our_vab_words.pkl`` (the words) and ``our_vab_idx.pkl``
  (word -> row): the pickles go through the restricted unpickler (:mod:`stages.readers.safe_pickle`),
  the ``.npy`` without pickling. Unknown words take the ``unk`` vector and POS ``OTHER``.
* optionally the evaluator's normalisation ``meta/mean.npy``, ``std.npy`` (T2M-GPT uses
  ``VQVAEV3_CB1024_CMT_H1024_NRES3/meta``); without them the view's ``t2m_mean``/``t2m_std`` are used,
  which are a recomputation and not byte-identical to the released files (§4.2).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from stages.evaluation.t2m_evaluator import PARTS, EvaluatorConfig, T2MEvaluator, load_modules

GLOVE_PREFIX = "our_vab"
CHECKPOINT_NAMES = ("text_mot_match/model/finest.tar", "t2m/text_mot_match/model/finest.tar", "model/finest.tar",
                    "finest.tar")


class OfficialEvaluatorError(ValueError):
    """An official evaluator or GloVe file is missing or not in the released layout (names the file)."""


def find_checkpoint(path: str | Path) -> Path:
    """``finest.tar`` itself, or found under a checkpoints folder (``.../text_mot_match/model/``)."""
    path = Path(path).expanduser()
    if path.is_file():
        return path
    if path.is_dir():
        for name in CHECKPOINT_NAMES:
            if (path / name).is_file():
                return path / name
        raise OfficialEvaluatorError(f"{path}: no {' or '.join(CHECKPOINT_NAMES[:2])} in this folder")
    raise OfficialEvaluatorError(f"{path}: no such evaluator file or folder")


def file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def load_glove(folder: str | Path, prefix: str = GLOVE_PREFIX) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """word -> vector (float32) from ``<prefix>_data.npy``, ``_words.pkl``, ``_idx.pkl``, and the files'
    digests. Every listed word must have a row; ``unk`` must be a word."""
    from stages.readers.errors import ReaderError
    from stages.readers.safe_pickle import load_array, load_pickle

    folder = Path(folder).expanduser()
    paths = {"data": folder / f"{prefix}_data.npy", "words": folder / f"{prefix}_words.pkl",
             "idx": folder / f"{prefix}_idx.pkl"}
    for path in paths.values():
        if not path.is_file():
            raise OfficialEvaluatorError(f"{path}: no such GloVe file (expected {prefix}_data.npy, "
                                         f"{prefix}_words.pkl, {prefix}_idx.pkl in {folder})")
    try:
        vectors, words, idx = load_array(paths["data"]), load_pickle(paths["words"]), load_pickle(paths["idx"])
    except ReaderError as exc:
        raise OfficialEvaluatorError(str(exc)) from None
    if not isinstance(vectors, np.ndarray) or vectors.ndim != 2 or vectors.dtype.kind != "f":
        raise OfficialEvaluatorError(f"{paths['data']}: expected a (N, D) float array, got "
                                     f"{getattr(vectors, 'shape', type(vectors).__name__)}")
    if not isinstance(words, (list, tuple)) or not all(isinstance(w, str) for w in words):
        raise OfficialEvaluatorError(f"{paths['words']}: expected a list of str words, got {type(words).__name__}")
    if not isinstance(idx, dict):
        raise OfficialEvaluatorError(f"{paths['idx']}: expected a dict word -> row, got {type(idx).__name__}")
    table: dict[str, np.ndarray] = {}
    for w in words:
        row = idx.get(w)
        if not isinstance(row, (int, np.integer)) or not 0 <= int(row) < vectors.shape[0]:
            raise OfficialEvaluatorError(f"{paths['idx']}: word {w!r} has no valid row in {paths['data'].name} "
                                         f"({vectors.shape[0]} rows): {row!r}")
        table[w] = np.asarray(vectors[int(row)], np.float32)
    if "unk" not in table:
        raise OfficialEvaluatorError(f"{paths['words']}: the word list has no 'unk' entry")
    return table, {name: file_digest(path) for name, path in paths.items()}


def _torch_load(path: Path) -> Any:
    """``torch.load(weights_only=True)``; numpy scalars (an ``epoch`` saved as ``np.int64``) are also
    allowed, nothing else."""
    import pickle

    import torch

    numpy_scalars = [np._core.multiarray.scalar, np.dtype,
                     *{type(np.dtype(t)) for t in (np.int32, np.int64, np.float32, np.float64, np.bool_)}]
    try:
        with torch.serialization.safe_globals(numpy_scalars):
            return torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError, AttributeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise OfficialEvaluatorError(f"{path}: not a readable torch checkpoint ({type(exc).__name__}: {first})") from None


def _config_from(states: dict[str, Any], word_dim: int) -> EvaluatorConfig:
    """The released sizes; the movement encoder's (and the pose width) from its weights' shapes."""
    cfg = EvaluatorConfig(dim_word=word_dim)
    move = states.get("movement_encoder") or {}
    first, second = move.get("main.0.weight"), move.get("main.3.weight")
    if first is not None and second is not None and first.ndim == 3 and second.ndim == 3:
        cfg = EvaluatorConfig(dim_pose=int(first.shape[1]) + 4, dim_word=word_dim,
                              dim_movement_enc_hidden=int(first.shape[0]), dim_movement_latent=int(second.shape[0]))
    return cfg


def load_official(checkpoint: str | Path, glove: str | Path, *, mean: np.ndarray | None = None,
                  std: np.ndarray | None = None, meta: str | Path | None = None, stats_name: str = "given",
                  device: str = "cpu") -> T2MEvaluator:
    """The official evaluator as a :class:`T2MEvaluator` (kind ``official``). Normalisation: ``meta``
    (a folder with ``mean.npy``, ``std.npy``) if given, else ``mean``/``std``."""
    import torch

    path = find_checkpoint(checkpoint)
    ckpt = _torch_load(path)
    if not isinstance(ckpt, dict):
        raise OfficialEvaluatorError(f"{path}: expected a dict of state dicts, got {type(ckpt).__name__}")
    missing = [p for p in PARTS if not isinstance(ckpt.get(p), dict)]
    if missing:
        raise OfficialEvaluatorError(f"{path}: no state dict {missing} (keys: {sorted(map(str, ckpt))})")
    vectors, glove_digests = load_glove(glove)
    word_dim = len(next(iter(vectors.values())))
    cfg = _config_from(ckpt, word_dim)
    try:
        modules = load_modules(cfg, {p: ckpt[p] for p in PARTS}, str(path))
    except ValueError as exc:
        raise OfficialEvaluatorError(str(exc)) from None
    stats_source = stats_name
    if meta is not None:
        from stages.readers.errors import ReaderError
        from stages.readers.safe_pickle import load_array

        try:
            mean, std = load_array(Path(meta) / "mean.npy"), load_array(Path(meta) / "std.npy")
        except ReaderError as exc:
            raise OfficialEvaluatorError(str(exc)) from None
        stats_source = str(Path(meta).name)
    if mean is None or std is None:
        raise OfficialEvaluatorError(f"{path}: pass the evaluator's normalisation (meta/mean.npy, std.npy) or the "
                                     f"view's t2m statistics")
    for name, arr in (("mean", mean), ("std", std)):
        if np.asarray(arr).size != cfg.dim_pose:
            raise OfficialEvaluatorError(f"{path}: {name} has {np.asarray(arr).size} values, the evaluator reads "
                                         f"{cfg.dim_pose}-d features")
    digest = hashlib.sha256((file_digest(path) + "".join(glove_digests[k] for k in sorted(glove_digests))).encode())
    info = {"checkpoint": {"name": path.name, "digest": file_digest(path), "epoch": _plain(ckpt.get("epoch"))},
            "glove": {"vocabulary": len(vectors), "dim": word_dim, "digests": glove_digests},
            "stats": stats_source}
    return T2MEvaluator(modules, cfg, vectors.get, mean, std, kind="official", digest="sha256:" + digest.hexdigest(),
                        info=info, device=device)


def _plain(v: Any) -> Any:
    if hasattr(v, "item"):
        return v.item()
    return v if isinstance(v, (int, float, str)) or v is None else str(v)


__all__ = ["OfficialEvaluatorError", "load_official", "load_glove", "find_checkpoint", "file_digest"]
