"""``motionpipe xpose smooth|refine-fingers`` (stages.cli.xpose), through a parser built here."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stages.cli import InputError
from stages.xpose import fingers, smoothing
from stages.cli import xpose as cli
from conftest import REPO


def run_cli(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="motionpipe")
    sub = parser.add_subparsers(dest="command", required=True)
    cli.register(sub)
    args = parser.parse_args(list(argv))
    return args.func(args)


def rotations(n: int, t: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = rng.normal(0, 0.4, (n, t, 52, 3))
    angle = np.linalg.norm(v, axis=-1)
    return fingers.rodrigues(v / angle[..., None], angle).astype(np.float32)


@pytest.fixture
def data(tmp_path: Path) -> Path:
    path = tmp_path / "in.npy"
    np.save(path, rotations(5, 12))
    return path


def test_smooth_writes_the_library_result(data, tmp_path, capsys):
    out = tmp_path / "out" / "smoothed.npy"
    assert run_cli("xpose", "smooth", str(data), "-o", str(out)) == 0
    got = np.load(out)
    assert got.dtype == np.float32 and got.shape == (5, 12, 52, 3, 3)
    assert np.array_equal(got, smoothing.smooth(np.load(data), mode="closed").rotmats)
    line = capsys.readouterr().out.strip()
    assert line.startswith("xpose smooth: mode=closed N=5 T=12") and "jitter body" in line
    assert sorted(p.name for p in out.parent.iterdir()) == ["smoothed.npy"]       # no temp file left


def test_smooth_with_lengths_and_fidelity(data, tmp_path):
    lengths = tmp_path / "lengths.npy"
    np.save(lengths, np.array([12, 8, 3, 12, 0]))
    out = tmp_path / "fid.npy"
    assert run_cli("xpose", "smooth", str(data), "-o", str(out), "--mode", "fidelity",
                   "--lengths", str(lengths), "--fidelity", "2") == 0
    R = np.load(data)
    valid = np.arange(12)[None] < np.array([12, 8, 3, 12, 0])[:, None]
    expected = smoothing.smooth(R, valid, mode="fidelity", fidelity=2.0).rotmats
    got = np.load(out)
    assert np.array_equal(got, expected) and np.array_equal(got[~valid], R[~valid])


def test_released_smooth_refused_where_it_diverges(data, tmp_path):
    with pytest.raises(InputError, match="diverges.*5 sequences"):
        run_cli("xpose", "smooth", str(data), "-o", str(tmp_path / "x.npy"), "--mode", "released")
    assert not (tmp_path / "x.npy").exists()


def test_released_smooth_with_batch_size(tmp_path):
    path = tmp_path / "r.npy"
    np.save(path, rotations(80, 6, seed=1))
    out = tmp_path / "s.npy"
    assert run_cli("xpose", "smooth", str(path), "-o", str(out), "--mode", "released", "--batch-size", "40") == 0
    assert np.array_equal(np.load(out), smoothing.smooth_released(np.load(path), batch_size=40))


def test_refine_fingers_and_axes(data, tmp_path, capsys):
    out, axes = tmp_path / "f.npy", tmp_path / "axes.npy"
    assert run_cli("xpose", "refine-fingers", str(data), "-o", str(out), "--axes-out", str(axes)) == 0
    expected = fingers.refine_fingers(np.load(data), mode="closed")
    assert np.array_equal(np.load(out), expected.rotmats)
    assert np.load(axes).shape == (30, 3) and np.array_equal(np.load(axes), expected.axes)
    line = capsys.readouterr().out
    assert "mode=closed axis=robust scope=dataset N=5" in line and "geodesic_rms_deg" in line


def test_refine_fingers_batch_scope_writes_one_block_per_batch(tmp_path, capsys):
    path = tmp_path / "r.npy"
    np.save(path, rotations(7, 5, seed=2))
    axes = tmp_path / "axes.npy"
    assert run_cli("xpose", "refine-fingers", str(path), "-o", str(tmp_path / "f.npy"), "--scope", "batch",
                   "--batch-size", "3", "--axes-out", str(axes)) == 0
    assert np.load(axes).shape == (3, 30, 3)
    assert "(one row block per batch)" in capsys.readouterr().out


def test_refine_fingers_released_leaves_last_frame(data, tmp_path):
    out = tmp_path / "f.npy"
    assert run_cli("xpose", "refine-fingers", str(data), "-o", str(out), "--mode", "released") == 0
    R, got = np.load(data), np.load(out)
    assert np.array_equal(got[:, -1], R[:, -1]) and not np.array_equal(got[:, :-1, 22:], R[:, :-1, 22:])


def test_input_errors(tmp_path):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((2, 3, 51, 3, 3), np.float32))
    with pytest.raises(InputError, match=r"bad.npy: expected float rotation matrices \(N, T, 52, 3, 3\)"):
        run_cli("xpose", "smooth", str(bad), "-o", str(tmp_path / "o.npy"))
    with pytest.raises(InputError, match="no such file"):
        run_cli("xpose", "refine-fingers", str(tmp_path / "missing.npy"), "-o", str(tmp_path / "o.npy"))
    good = tmp_path / "good.npy"
    np.save(good, rotations(2, 4))
    lengths = tmp_path / "l.npy"
    np.save(lengths, np.array([4, 5]))
    with pytest.raises(InputError, match=r"l.npy: lengths must lie in 0..4"):
        run_cli("xpose", "smooth", str(good), "-o", str(tmp_path / "o.npy"), "--lengths", str(lengths))
    nan = rotations(2, 4)
    nan[1, 2, 30, 0, 0] = np.nan
    np.save(good, nan)
    with pytest.raises(InputError, match="sequence 1, frame 2"):
        run_cli("xpose", "refine-fingers", str(good), "-o", str(tmp_path / "o.npy"))


def test_end_to_end_through_python_m_pipeline(data, tmp_path):
    out = tmp_path / "e2e.npy"
    proc = subprocess.run([sys.executable, "-m", "pipeline", "xpose", "smooth", str(data), "-o", str(out)],
                          capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert np.array_equal(np.load(out), smoothing.smooth(np.load(data), mode="closed").rotmats)
