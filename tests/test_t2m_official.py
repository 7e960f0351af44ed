"""The official text-to-motion evaluator loader (stages/evaluation/t2m_official.py) on files written
here in the released layout: ``finest.tar`` (torch.save of the three state dicts with the released
key names and full shapes, listed below from text-to-motion's module structure) and the GloVe triple
(``our_vab_data.npy``, ``our_vab_words.pkl``, ``our_vab_idx.pkl``)."""

from __future__ import annotations

import collections
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from stages.evaluation.t2m_official import OfficialEvaluatorError, load_glove, load_official


def _gru(prefix: str, inp: int, hidden: int) -> dict[str, tuple[int, ...]]:
    out = {}
    for suffix in ("", "_reverse"):
        out.update({f"{prefix}weight_ih_l0{suffix}": (3 * hidden, inp),
                    f"{prefix}weight_hh_l0{suffix}": (3 * hidden, hidden),
                    f"{prefix}bias_ih_l0{suffix}": (3 * hidden,), f"{prefix}bias_hh_l0{suffix}": (3 * hidden,)})
    return out


def _head(hidden: int, out: int) -> dict[str, tuple[int, ...]]:
    return {"output_net.0.weight": (hidden, 2 * hidden), "output_net.0.bias": (hidden,),
            "output_net.1.weight": (hidden,), "output_net.1.bias": (hidden,),
            "output_net.3.weight": (out, hidden), "output_net.3.bias": (out,), "hidden": (2, 1, hidden)}


def released_shapes(move_hidden: int = 512, move_latent: int = 512) -> dict[str, dict[str, tuple[int, ...]]]:
    """TextEncoderBiGRUCo(300, 15, 512, 512), MotionEncoderBiGRUCo(512, 1024, 512),
    MovementConvEncoder(259, hidden, latent): the keys of their state dicts."""
    return {
        "movement_encoder": {"main.0.weight": (move_hidden, 259, 4), "main.0.bias": (move_hidden,),
                             "main.3.weight": (move_latent, move_hidden, 4), "main.3.bias": (move_latent,),
                             "out_net.weight": (move_latent, move_latent), "out_net.bias": (move_latent,)},
        "text_encoder": {"pos_emb.weight": (300, 15), "pos_emb.bias": (300,), "input_emb.weight": (512, 300),
                         "input_emb.bias": (512,), **_gru("gru.", 512, 512), **_head(512, 512)},
        "motion_encoder": {"input_emb.weight": (1024, move_latent), "input_emb.bias": (1024,),
                           **_gru("gru.", 1024, 1024), **_head(1024, 512)},
    }


def write_finest(path: Path, shapes: dict | None = None, edit=None, legacy: bool = False) -> Path:
    g = torch.Generator().manual_seed(0)
    ckpt = {part: {k: torch.randn(s, generator=g) * 0.05 for k, s in keys.items()}
            for part, keys in (shapes or released_shapes()).items()}
    ckpt.update(epoch=17, iter=1234, opt_text_encoder={"state": {}, "param_groups": [{"lr": 1e-4, "params": [0]}]})
    if edit:
        edit(ckpt)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, path, _use_new_zipfile_serialization=not legacy)
    return path


def write_glove(folder: Path, words=("unk", "sos", "eos", "a", "person", "walk", "left", "forward"),
                idx: dict | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    np.save(folder / "our_vab_data.npy", rng.standard_normal((len(words), 300)).astype(np.float32))
    with open(folder / "our_vab_words.pkl", "wb") as f:
        pickle.dump(list(words), f, protocol=2)
    with open(folder / "our_vab_idx.pkl", "wb") as f:
        pickle.dump(idx if idx is not None else {w: i for i, w in enumerate(words)}, f)
    return folder


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("official")
    return (write_finest(root / "checkpoints" / "t2m" / "text_mot_match" / "model" / "finest.tar"),
            write_glove(root / "glove"))


def _load(finest, glove, **kw):
    return load_official(finest, glove, mean=np.zeros(263), std=np.ones(263), **kw)


def test_loads_the_released_layout_and_embeds_to_512(files):
    finest, glove = files
    ev = _load(finest.parents[3], glove)  # the checkpoints folder: finds t2m/text_mot_match/model/finest.tar
    assert ev.kind == "official" and ev.cfg.dim_motion_hidden == 1024 and ev.cfg.dim_movement_latent == 512
    texts = ev.embed_texts([["a/DET", "person/NOUN", "walk/VERB", "forward/ADV"], ["person/NOUN"]])
    rng = np.random.default_rng(1)
    m1, m2 = rng.standard_normal((40, 263)), rng.standard_normal((64, 263))
    motions = ev.embed_motions([m1, m2])
    assert texts.shape == (2, 512) and motions.shape == (2, 512)
    assert np.isfinite(texts).all() and np.isfinite(motions).all() and not np.allclose(texts[0], texts[1])
    assert np.allclose(ev.embed_motions([m1]), motions[:1], atol=1e-5)  # zero padding does not leak in
    # a word outside the vocabulary is 'unk' with POS OTHER, exactly
    assert np.array_equal(ev.embed_texts([["zebra/NOUN"]]), ev.embed_texts([["unk/OTHER"]]))
    info = ev.describe()
    assert info["checkpoint"]["epoch"] == 17 and info["glove"]["vocabulary"] == 8
    assert info["digest"].startswith("sha256:") and set(info["glove"]["digests"]) == {"data", "words", "idx"}


def _out_net(state, x):
    import torch.nn.functional as F

    h = F.linear(x, state["output_net.0.weight"], state["output_net.0.bias"])
    h = F.layer_norm(h, h.shape[-1:], state["output_net.1.weight"], state["output_net.1.bias"])
    return F.linear(F.leaky_relu(h, 0.2), state["output_net.3.weight"], state["output_net.3.bias"])


def _bigru_last(state, x):
    """Final forward/backward hidden states of the state dict's BiGRU over one unpadded sequence."""
    hidden = state["hidden"].shape[-1]
    gru = torch.nn.GRU(x.shape[-1], hidden, batch_first=True, bidirectional=True)
    gru.load_state_dict({k[4:]: v for k, v in state.items() if k.startswith("gru.")})
    _, last = gru(x[None], state["hidden"])
    return torch.cat([last[0], last[1]], dim=-1)


def test_official_embeddings_match_a_direct_computation(files):
    """The same numbers as the released forward pass, written out with torch ops from the file's tensors."""
    import torch.nn.functional as F

    finest, glove = files
    ckpt = torch.load(finest, weights_only=True)
    mean, std = np.linspace(-1, 1, 263), np.linspace(0.5, 2, 263)
    ev = load_official(finest, glove, mean=mean, std=std)
    motion = np.random.default_rng(2).standard_normal((44, 263))
    mv, mo = ckpt["movement_encoder"], ckpt["motion_encoder"]
    x = torch.from_numpy(((motion - mean) / std)[:, :-4]).float().T[None]  # (1, 259, 44), contacts dropped
    x = F.pad(x, (0, 196 - 44))  # the reference pads to 196 frames with zeros
    h = F.leaky_relu(F.conv1d(x, mv["main.0.weight"], mv["main.0.bias"], stride=2, padding=1), 0.2)
    h = F.leaky_relu(F.conv1d(h, mv["main.3.weight"], mv["main.3.bias"], stride=2, padding=1), 0.2)
    moves = F.linear(h[0].T, mv["out_net.weight"], mv["out_net.bias"])[:44 // 4]
    emb = _bigru_last(mo, F.linear(moves, mo["input_emb.weight"], mo["input_emb.bias"]))
    with torch.no_grad():
        want = _out_net(mo, emb)[0].double().numpy()
    assert np.allclose(ev.embed_motions([motion])[0], want, atol=1e-5)

    te = ckpt["text_encoder"]
    table, _ = load_glove(glove)
    words = ["sos", "person", "walk", "left", "eos"]
    pos = [14, 1, 12, 9, 14]  # OTHER, NOUN, Act_VIP (walk), Loc_VIP (left), OTHER
    w = torch.from_numpy(np.stack([table[k] for k in words]))
    inp = w + F.linear(F.one_hot(torch.tensor(pos), 15).float(), te["pos_emb.weight"], te["pos_emb.bias"])
    emb = _bigru_last(te, F.linear(inp, te["input_emb.weight"], te["input_emb.bias"]))
    with torch.no_grad():
        want = _out_net(te, emb)[0].double().numpy()
    got = ev.embed_texts([["person/NOUN", "walk/VERB", "left/ADJ"]])[0]
    assert np.allclose(got, want, atol=1e-5)


def test_a_legacy_format_file_with_numpy_scalars_loads(tmp_path, files):
    def numpy_epoch(ckpt):
        ckpt["epoch"] = np.int64(17)

    finest = write_finest(tmp_path / "finest.tar", edit=numpy_epoch, legacy=True)  # torch < 1.6 layout
    assert _load(finest, files[1]).describe()["checkpoint"]["epoch"] == 17


def test_movement_sizes_come_from_the_weights(tmp_path, files):
    finest = write_finest(tmp_path / "finest.tar", released_shapes(move_hidden=256, move_latent=384))
    ev = _load(finest, files[1])
    assert (ev.cfg.dim_movement_enc_hidden, ev.cfg.dim_movement_latent) == (256, 384)
    assert ev.embed_motions([np.zeros((48, 263))]).shape == (1, 512)


def test_wrong_keys_or_shapes_name_the_file_and_the_key(tmp_path, files):
    glove = files[1]

    def rename(ckpt):
        ckpt["text_encoder"]["gru.weight_ih"] = ckpt["text_encoder"].pop("gru.weight_ih_l0")

    bad = write_finest(tmp_path / "a" / "finest.tar", edit=rename)
    with pytest.raises(OfficialEvaluatorError, match=r"a/finest.tar: text_encoder: missing keys "
                                                     r"\['gru.weight_ih_l0'\], unexpected keys \['gru.weight_ih'\]"):
        _load(bad, glove)
    shapes = released_shapes()
    shapes["text_encoder"]["input_emb.weight"] = (256, 300)
    with pytest.raises(OfficialEvaluatorError, match=r"b/finest.tar: text_encoder.input_emb.weight has shape "
                                                     r"\(256, 300\), expected \(512, 300\)"):
        _load(write_finest(tmp_path / "b" / "finest.tar", shapes), glove)
    with pytest.raises(OfficialEvaluatorError, match=r"c/finest.tar: no state dict \['motion_encoder'\]"):
        _load(write_finest(tmp_path / "c" / "finest.tar", edit=lambda c: c.pop("motion_encoder")), glove)
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "finest.tar").write_bytes(b"not a torch file")
    with pytest.raises(OfficialEvaluatorError, match="d/finest.tar: not a readable torch checkpoint"):
        _load(tmp_path / "d" / "finest.tar", glove)
    with pytest.raises(OfficialEvaluatorError, match="no text_mot_match/model/finest.tar"):
        _load(tmp_path, glove)


def test_glove_files_are_checked_and_never_run_code(tmp_path):
    table, digests = load_glove(write_glove(tmp_path / "ok"))
    assert table["walk"].shape == (300,) and table["walk"].dtype == np.float32 and len(digests) == 3
    with pytest.raises(OfficialEvaluatorError, match=r"no_unk/our_vab_words.pkl: the word list has no 'unk'"):
        load_glove(write_glove(tmp_path / "no_unk", words=("a", "b")))
    with pytest.raises(OfficialEvaluatorError, match=r"bad_idx/our_vab_idx.pkl: word 'b' has no valid row"):
        load_glove(write_glove(tmp_path / "bad_idx", words=("unk", "b"), idx={"unk": 0, "b": 9}))
    evil = write_glove(tmp_path / "evil")
    with open(evil / "our_vab_idx.pkl", "wb") as f:
        pickle.dump(collections.Counter({"unk": 0}), f)  # a global outside the allow-list
    with pytest.raises(OfficialEvaluatorError,
                       match=r"evil/our_vab_idx.pkl: refused to unpickle global 'collections.Counter'"):
        load_glove(evil)
    (tmp_path / "ok" / "our_vab_data.npy").unlink()
    with pytest.raises(OfficialEvaluatorError, match="ok/our_vab_data.npy: no such GloVe file"):
        load_glove(tmp_path / "ok")


def test_motionpipe_eval_with_the_official_evaluator(tmp_path, files, monkeypatch):
    import json
    from dataclasses import asdict

    from test_eval_t2m import write_hml

    from pipeline.cli import main
    from stages.models.t2mgpt_vq import VQ_PRESETS, VQVAE
    from stages.training.checkpoint import save_checkpoint

    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    torch.manual_seed(0)
    vq = VQVAE(VQ_PRESETS["tiny"])
    stats = {"mean": torch.zeros(263), "std": torch.ones(263), "names": ["t2m_mean", "t2m_std"]}
    save_checkpoint(tmp_path / "vq.pt", {"kind": "t2mgpt-vq", "model": vq.state_dict(), "preset": "tiny", "step": 0,
                                         "config": asdict(VQ_PRESETS["tiny"]), "stats": stats})
    shards = write_hml(tmp_path / "hml")
    finest, glove = files
    out = tmp_path / "vq_metrics.json"
    argv = ["eval", str(tmp_path / "vq.pt"), "--dataset", str(shards), "--official-evaluator", str(finest),
            "--glove", str(glove), "--seeds", "1", "--batch-size", "4", "-o", str(out)]
    assert main(argv) == 0
    result = json.loads(out.read_text())
    assert result["mode"] == "reconstruction" and result["evaluator"]["kind"] == "official"
    assert result["evaluator"]["checkpoint"]["epoch"] == 17 and result["model"]["kind"] == "t2mgpt-vq"
    assert result["dataset"]["items"] == 15 and result["metrics"]["mpjpe_mm"]["n"] == 1
    first = out.read_bytes()
    assert main(argv) == 0 and out.read_bytes() == first  # identical bytes on rerun
