"""The text-to-motion evaluation protocol of T2M-GPT (``GPT_eval_multi.py``, ``VQ_eval.py``;
humanml3d_t2mgpt.md §5.2, §5.7), over a shard folder's test split.

Items (``dataset_TM_eval``): a clip with 40 <= T < 200 frames and its whole-clip captions is one
item; a caption with a time span is its own item (frames ``int(start fps):int(end fps)``, the same
length rule). Repetition ``r`` draws everything from ``seed + r``: the item order (shuffled, batches
of 32, the last partial batch dropped), each item's caption (uniform) and crop (length
``(T // 4) * 4`` with probability 2/3, else ``(T // 4 - 1) * 4``, uniform offset), the generation's
sampling and the metrics' index draws. Per repetition:

* generation (:func:`evaluate_generation`): one motion per item from its caption; R-precision top-1/2/3
  and matching score within each batch, FID (real vs generated embeddings), diversity (300 pairs,
  min(100, N - 1) when N <= 300; the reference asserts N > 100), multimodality (``mm_generations`` = 30 generations for
  the first ``mm_texts`` items, 10 pairs); the same retrieval metrics and diversity on the real motions.
* reconstruction (:func:`evaluate_reconstruction`): each real crop through the VQ-VAE; FID against the
  real crops, the retrieval metrics, and MPJPE in mm on joints recovered from the de-normalised
  features (``recover_from_ric``), global and root-aligned.

Each metric is summarised over the repetitions by :func:`stages.evaluation.intervals.summarise`
(mean, T2M-GPT's 1.96·std/√n, ACTOR's, Student-t 95 %).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from stages.evaluation.t2m_evaluator import crop_window


@dataclass(frozen=True)
class ProtocolParams:
    repeats: int = 20
    seed: int = 0               # repetition r uses seed + r
    batch_size: int = 32
    split: str = "test"
    min_length: int = 40        # 40 <= T < 200 (HumanML3D; KIT uses 24)
    max_length: int = 200
    max_motion_length: int = 196
    unit_length: int = 4
    diversity_times: int = 300
    mm_texts: int = 100         # the reference uses every test item; 0 turns multimodality off
    mm_generations: int = 30
    mm_pairs: int = 10
    categorical: bool = True    # GPT_eval_multi.py samples; False = greedy


@dataclass
class EvalItem:
    key: str
    motion: np.ndarray                               # (T, 263) raw features
    captions: list[tuple[str, list[str]]] = field(default_factory=list)   # (text, word/POS tokens)


def load_items(shards: str | Path, split: str, *, min_length: int = 40, max_length: int = 200) -> list[EvalItem]:
    """The split's evaluation items, sorted by key (``clip`` or ``clip#k`` for the k-th span caption)."""
    from stages.evaluation.t2m_evaluator import caption_tokens
    from stages.shards.format import ShardSet

    root = Path(shards)
    splits = ShardSet(root).manifest["splits"]
    if split not in splits:
        raise ValueError(f"{root / 'shards.json'}: no split {split!r} (has {sorted(splits)})")
    reader = ShardSet(root, split)
    items: list[EvalItem] = []
    for j in range(len(reader.shard_paths())):
        for sample in reader.iter_shard(j):
            motion, meta = np.asarray(sample["motion"], np.float32), sample["json"]
            fps = float(meta.get("fps") or 20.0)
            tokens = list(meta.get("tokens") or [])
            whole: list[tuple[str, list[str]]] = []
            for k, cap in enumerate(meta.get("captions") or []):
                text = str(cap.get("text", "")).strip()
                if not text:
                    continue
                toks = caption_tokens(text, tokens[k] if k < len(tokens) else None)
                start, end = (_num(cap.get(name)) for name in ("start", "end"))
                if start == 0.0 and end == 0.0:
                    whole.append((text, toks))
                    continue
                piece = motion[int(start * fps):int(end * fps)]
                if min_length <= len(piece) < max_length:
                    items.append(EvalItem(f"{sample['__key__']}#{k}", piece, [(text, toks)]))
            if whole and min_length <= len(motion) < max_length:
                items.append(EvalItem(str(sample["__key__"]), motion, whole))
    return sorted(items, key=lambda it: it.key)


def _num(v: Any) -> float:
    x = float(v or 0.0)
    return 0.0 if math.isnan(x) else x


@dataclass
class Batch:
    positions: list[int]
    texts: list[str]
    tokens: list[list[str]]
    motions: list[np.ndarray]


def repetition(items: Sequence[EvalItem], r: int, p: ProtocolParams) -> list[Batch]:
    """Repetition ``r``'s batches: shuffled order, drop_last, a caption and a crop per item."""
    rng = np.random.default_rng([p.seed + r, 0x72E9])
    order = rng.permutation(len(items))
    batches = []
    for b in range(len(items) // p.batch_size):
        batch = Batch([], [], [], [])
        for pos in range(b * p.batch_size, (b + 1) * p.batch_size):
            item = items[int(order[pos])]
            text, toks = item.captions[int(rng.integers(len(item.captions)))]
            start, length = crop_window(item.motion.shape[0], rng, p.unit_length, p.max_motion_length)
            batch.positions.append(pos)
            batch.texts.append(text)
            batch.tokens.append(toks)
            batch.motions.append(item.motion[start:start + length])
        batches.append(batch)
    return batches


def _seed64(*parts: Any) -> int:
    digest = hashlib.blake2b(repr(parts).encode(), digest_size=8, person=b"mp-t2m-proto").digest()
    return int.from_bytes(digest, "little") >> 1


def _check(items: Sequence[EvalItem], p: ProtocolParams, mm: bool = True) -> None:
    if p.repeats < 1:
        raise ValueError(f"t2m protocol: repeats must be >= 1, not {p.repeats}")
    if mm and p.mm_texts > 0 and not p.mm_generations > p.mm_pairs >= 1:
        raise ValueError(f"t2m protocol: multimodality needs mm_generations > mm_pairs >= 1 "
                         f"(got {p.mm_generations}, {p.mm_pairs}); or mm_texts = 0")
    if len(items) < max(2, p.batch_size):
        raise ValueError(f"t2m protocol: {len(items)} items in split {p.split!r}, fewer than one batch of "
                         f"{p.batch_size} (lower batch_size for a tiny dataset)")


def _diversity_times(n: int, p: ProtocolParams) -> int:
    return p.diversity_times if n > p.diversity_times else min(100, n - 1)


def _retrieval(prefix: str, texts: np.ndarray, motions: np.ndarray, p: ProtocolParams, out: dict) -> None:
    from stages.evaluation import metrics

    top = metrics.r_precision(texts, motions, batch=p.batch_size, top_k=3)
    for k in range(3):
        out[f"{prefix}r_precision_top{k + 1}"] = float(top[k])
    out[f"{prefix}matching_score"] = metrics.matching_score(texts, motions, batch=p.batch_size)


def _shared_metrics(t: np.ndarray, m: np.ndarray, g: np.ndarray, p: ProtocolParams,
                    rng: np.random.Generator) -> dict[str, Any]:
    """One repetition's metrics common to both protocols, from text (t), real (m) and generated or
    reconstructed (g) motion embeddings: R-precision and matching score of both, FID, diversity."""
    from stages.evaluation import metrics

    times = _diversity_times(len(m), p)
    out: dict[str, Any] = {}
    _retrieval("", t, g, p, out)
    _retrieval("real_", t, m, p, out)
    out["fid"] = _fid(m, g)
    out["real_diversity"] = metrics.diversity_t2m(m, times, rng)
    out["diversity"] = metrics.diversity_t2m(g, times, rng)
    return out


def _fid(real: np.ndarray, other: np.ndarray) -> float | None:
    from stages.evaluation import metrics

    try:
        return metrics.fid(real, other)
    except ValueError:  # too few or degenerate embeddings: reported as missing, not a crash
        return None


def evaluate_generation(items: Sequence[EvalItem], evaluator: Any,
                        generate: Callable[[list[str], Any], list[np.ndarray]], p: ProtocolParams,
                        device: str = "cpu") -> dict:
    """The generation protocol (module docstring). ``generate(texts, torch_generator)`` returns one
    raw (T, 263) motion per caption; ``evaluator`` has ``embed_texts(tokens)`` / ``embed_motions``."""
    import torch

    from stages.evaluation import metrics

    _check(items, p)
    per_rep: list[dict] = []
    lengths: dict[str, list[int]] = {"real": [], "generated": []}
    for r in range(p.repeats):
        gen = torch.Generator(device=device).manual_seed(_seed64(p.seed + r, "generate"))
        batches = repetition(items, r, p)
        et, em, eg, texts = [], [], [], []
        for batch in batches:
            motions = generate(batch.texts, gen)
            et.append(evaluator.embed_texts(batch.tokens))
            em.append(evaluator.embed_motions(batch.motions))
            eg.append(evaluator.embed_motions(motions))
            texts += batch.texts
            if r == 0:
                lengths["real"] += [m.shape[0] for m in batch.motions]
                lengths["generated"] += [m.shape[0] for m in motions]
        t, m, g = np.concatenate(et), np.concatenate(em), np.concatenate(eg)
        rng = np.random.default_rng([p.seed + r, 0xD1F])
        out = _shared_metrics(t, m, g, p, rng)
        n_mm = min(p.mm_texts, len(texts))
        if n_mm > 0:
            runs = [g[:n_mm]]
            for _ in range(p.mm_generations - 1):
                runs.append(np.concatenate([evaluator.embed_motions(generate(texts[i:i + p.batch_size], gen))
                                            for i in range(0, n_mm, p.batch_size)])[:n_mm])
            out["multimodality"] = metrics.multimodality_t2m(np.stack(runs, axis=1), p.mm_pairs, rng)
        per_rep.append(out)
    result = _summaries(per_rep)
    result["counts"] = {"items": len(items), "scored_per_repeat": len(items) // p.batch_size * p.batch_size,
                        "batches_per_repeat": len(items) // p.batch_size,
                        "diversity_times": _diversity_times(len(items) // p.batch_size * p.batch_size, p),
                        "mm_texts": min(p.mm_texts, len(items) // p.batch_size * p.batch_size)}
    result["lengths"] = _length_buckets(lengths)
    return result


def evaluate_reconstruction(items: Sequence[EvalItem], evaluator: Any,
                            reconstruct: Callable[[list[np.ndarray]], list[np.ndarray]], p: ProtocolParams) -> dict:
    """The VQ-VAE reconstruction protocol: ``reconstruct(raw motions) -> raw motions`` per batch."""
    from stages.evaluation import metrics
    from stages.features.hml263_recover import recover_from_ric

    _check(items, p, mm=False)
    per_rep: list[dict] = []
    for r in range(p.repeats):
        et, em, eg, real_j, rec_j = [], [], [], [], []
        for batch in repetition(items, r, p):
            recon = reconstruct(batch.motions)
            et.append(evaluator.embed_texts(batch.tokens))
            em.append(evaluator.embed_motions(batch.motions))
            eg.append(evaluator.embed_motions(recon))
            for real, rec in zip(batch.motions, recon):
                n = min(real.shape[0], rec.shape[0])
                real_j.append(recover_from_ric(np.asarray(real[:n], np.float32)))
                rec_j.append(recover_from_ric(np.asarray(rec[:n], np.float32)))
        t, m, g = np.concatenate(et), np.concatenate(em), np.concatenate(eg)
        rng = np.random.default_rng([p.seed + r, 0xD1F])
        out = _shared_metrics(t, m, g, p, rng)
        pj, tj = np.concatenate(rec_j), np.concatenate(real_j)
        out["mpjpe_mm"] = metrics.mpjpe(pj, tj, scale_to_mm=1000.0)
        out["mpjpe_root_aligned_mm"] = metrics.mpjpe(pj, tj, scale_to_mm=1000.0, root_aligned=True)
        per_rep.append(out)
    result = _summaries(per_rep)
    scored = len(items) // p.batch_size * p.batch_size
    result["counts"] = {"items": len(items), "scored_per_repeat": scored,
                        "batches_per_repeat": len(items) // p.batch_size,
                        "diversity_times": _diversity_times(scored, p)}
    return result


def _summaries(per_rep: list[dict]) -> dict:
    from stages.evaluation.intervals import summarise

    out: dict[str, Any] = {}
    for name in sorted({k for rep in per_rep for k in rep}):
        values = [rep.get(name) for rep in per_rep]
        if all(v is not None and math.isfinite(v) for v in values):
            out[name] = summarise(values, name=name)
        else:
            out[name] = {"name": name, "n": len(values), "values": values,
                         "error": "not computable in some repetitions (too few or degenerate embeddings)"}
    return {"metrics": out}


def _length_buckets(lengths: dict[str, list[int]], width: int = 40) -> dict:
    """Repetition 0's mean generated vs real length per real-length bucket of ``width`` frames, in
    the :func:`stages.evaluation.lengths.length_table` layout (a "class" per bucket)."""
    real, gen = np.asarray(lengths["real"], np.float64), np.asarray(lengths["generated"], np.float64)
    rows = []
    for b in sorted(set((real // width).astype(int).tolist())):
        sel = (real // width).astype(int) == b
        rows.append({"class_id": int(b), "name": f"{b * width}-{(b + 1) * width - 1}",
                     "real_mean": float(real[sel].mean()), "generated_mean": float(gen[sel].mean()),
                     "real_count": int(sel.sum()), "generated_count": int(sel.sum())})
    return {"classes": rows, "bucket_frames": width, "real_mean": float(real.mean()) if real.size else None,
            "generated_mean": float(gen.mean()) if gen.size else None}


# -- the T2M-GPT models as protocol callables ------------------------------------------------------------

def make_generate(vq: Any, gpt: Any, text_encoder: Any, mean: np.ndarray, std: np.ndarray, *,
                  categorical: bool = True, max_motion_length: int = 196, fallback_code: int = 1):
    """``generate(texts, generator)`` from a VQ-VAE + GPT (``T2MGPT.sample`` batched over the captions,
    ``VQVAE.decode`` per row, de-normalised with the VQ's ``mean``/``std``). A row the GPT ends at once
    decodes ``fallback_code`` instead, as the reference's ``except`` branch does (code 1); ``generate.stats
    ["empty"]`` counts them."""
    import torch

    device = next(vq.parameters()).device
    mean64, std64 = np.asarray(mean, np.float64).reshape(1, -1), np.asarray(std, np.float64).reshape(1, -1)
    stats = {"empty": 0, "calls": 0}

    def generate(texts: list[str], generator) -> list[np.ndarray]:
        with torch.no_grad():
            feats = text_encoder.encode(list(texts)).float().to(device)
            rows = gpt.sample(feats, categorical=categorical, generator=generator)
            out = []
            for codes in rows:
                stats["calls"] += 1
                if codes.numel() == 0:
                    stats["empty"] += 1
                    codes = torch.tensor([fallback_code], device=device)
                x = vq.decode(codes.reshape(1, -1).long().to(device))[0, :max_motion_length]
                out.append(x.double().cpu().numpy() * std64 + mean64)
        return out

    generate.stats = stats  # type: ignore[attr-defined]
    return generate


def make_reconstruct(vq: Any, mean: np.ndarray, std: np.ndarray):
    """``reconstruct(raw motions)``: normalise with the VQ's statistics, ``VQVAE`` forward in eval mode
    (no codebook update), de-normalise. Motions of equal length run as one batch."""
    import torch

    device = next(vq.parameters()).device
    mean64, std64 = np.asarray(mean, np.float64).reshape(1, -1), np.asarray(std, np.float64).reshape(1, -1)

    def reconstruct(motions: list[np.ndarray]) -> list[np.ndarray]:
        out: list[np.ndarray | None] = [None] * len(motions)
        by_len: dict[int, list[int]] = {}
        for i, m in enumerate(motions):
            by_len.setdefault(m.shape[0], []).append(i)
        with torch.no_grad():
            for length in sorted(by_len):
                ids = by_len[length]
                x = np.stack([(np.asarray(motions[i], np.float64) - mean64) / std64 for i in ids]).astype(np.float32)
                y, _, _ = vq.eval()(torch.from_numpy(x).to(device))
                for i, row in zip(ids, y.double().cpu().numpy()):
                    out[i] = row * std64 + mean64
        return out  # type: ignore[return-value]

    return reconstruct


def protocol_record(p: ProtocolParams, mode: str = "generation") -> dict:
    """The settings the JSON records (the generation-only ones left out for reconstruction)."""
    out = {**asdict(p), "seeds": [p.seed + r for r in range(p.repeats)], "drop_last": True}
    if mode == "reconstruction":
        for key in ("mm_texts", "mm_generations", "mm_pairs", "categorical"):
            out.pop(key)
    return out
