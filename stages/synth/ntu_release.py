"""Release-shaped synthetic NTU RGB+D 120: a fraction of the release's file names, clip lengths and
body counts, written fast (``motionpipe synth --scale F``).

* **Names**: the 114,480 samples of NTU-120 (sources.md §1.1: 120 actions x 954 samples each) as
  ``SsssCcccPpppRrrrAaaa`` names over setups 1-32, cameras 1-3, performers 1-106 and replications
  1-2. Which setup/performer pairs the release holds is not reproduced [I]: every name is
  well-formed and unique, and every action has the same share as in the release. ``--scale F``
  keeps a seeded random ``round(F * 114480)`` of them.
* **Missing skeletons**: the release lists 535 samples without a skeleton file
  (``NTU_RGBD120_samples_with_missing_skeletons.txt``); the same share of the chosen names is left
  out and listed in that file.
* **Lengths** [I]: log-normal, median 70 frames, clipped to 30-300 (the release's clips run about
  1-10 s at 30 fps). **Bodies**: 2 for the mutual actions A050-A060 and A106-A120, else 1.
* **Content**: a small bank of procedural motions (``stages.synth.motion``) is made once per
  action kind; each file takes its own window of one, its own place in the room and its own
  jitter, so every file has distinct bytes. :func:`release_clip` gives a written sample's bodies
  with their bank motion and frames (what ``stages.synth.xpose_release`` builds its ExPose
  detections from).

The text is written by :func:`skeleton_text`, which formats each distinct value once (values on
0.1 mm / 0.01 px grids, looked up in tables of pre-formatted tokens) and joins the tokens in one
call: the bytes equal what :func:`stages.synth.ntu_writer.skeleton_bytes` writes for the same
bodies (tests/test_ntu_release.py), at tens of MB/s instead of 3.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stages.synth import motion as mo
from stages.synth.release_scale import release_subset
from stages.synth.ntu_dataset import NTU_ACTION, smpl_to_kinect25
from stages.synth.ntu_writer import LEAF_JOINTS, NUM_JOINTS, format_number, project

RELEASE_SAMPLES = 114_480  # NTU RGB+D 120 (sources.md §1.1)
RELEASE_MISSING = 535  # samples of NTU-120 without a skeleton file (the release's missing list)
MISSING_LIST = "NTU_RGBD120_samples_with_missing_skeletons.txt"
MUTUAL = frozenset(range(50, 61)) | frozenset(range(106, 121))
BODY_ID = 72057594037931000

_XYZ_DECIMALS = 4  # 0.1 mm grid (metres)
_PIXEL_DECIMALS = 2  # 0.01 px grid
_XYZ_RANGE = (-8.0, 12.0)
_PIXEL_RANGE = (-1000.0, 3000.0)  # the placement keeps z >= 1.2 m, so pixels stay well inside
_MIN_DEPTH = 1.2
_BANK_FRAMES = 120
_ORIENT = ("0.9238795", "0", "0.3826834", "0")  # the writer's default joint orientation (w x y z)


@dataclass(frozen=True)
class Release:
    """One NTU release's name space (sources.md §1.1, §1.4 [V])."""
    samples: int
    actions: int
    setups: int
    performers: int
    missing: int
    missing_list: str


RELEASES = {
    "ntu120": Release(RELEASE_SAMPLES, 120, 32, 106, RELEASE_MISSING, MISSING_LIST),
    "ntu60": Release(56_880, 60, 17, 40, 302, "NTU_RGBD_samples_with_missing_skeletons.txt"),
}


def release_names(release: str = "ntu120") -> list[str]:
    """Every sample name of the release, in release order (action fastest)."""
    r = RELEASES[release]
    per_action = r.samples // r.actions  # 954 (NTU-120) / 948 (NTU-60)
    names = []
    for n in range(r.samples):
        action = n % r.actions + 1
        rest = n // r.actions
        camera = rest % 3 + 1
        replication = (rest // 3) % 2 + 1
        slot = rest // 6
        setup = slot % r.setups + 1
        performer = 1 + ((setup - 1) * 5 + slot // r.setups) % r.performers
        names.append(f"S{setup:03d}C{camera:03d}P{performer:03d}R{replication:03d}A{action:03d}")
    assert per_action * r.actions == r.samples
    return names


def chosen_samples(scale: float, seed: int = 0, release: str = "ntu120") -> tuple[list[str], list[str]]:
    """(names to write, names listed as missing) at fraction ``scale`` of the release, sorted."""
    r = RELEASES[release]
    names = release_names(release)
    rng = np.random.default_rng(seed)
    picked = sorted(names[i] for i in release_subset(scale, r.samples, rng))
    n_missing = round(len(picked) * r.missing / r.samples)
    missing = set(rng.choice(picked, size=n_missing, replace=False).tolist()) if n_missing else set()
    return [n for n in picked if n not in missing], sorted(missing)


def clip_frames(rng: np.random.Generator) -> int:
    return int(np.clip(np.round(rng.lognormal(np.log(70.0), 0.45)), 30, 300))


def _grid_token(k: int, decimals: int) -> str:
    """``format_number(k / 10**decimals)`` by integer arithmetic: exact while the value has at most
    7 significant digits (|value| < 10**(7 - decimals)), which the grids below guarantee."""
    if k == 0:
        return "0"
    whole, frac = divmod(abs(k), 10 ** decimals)
    text = f"{whole}.{frac:0{decimals}d}".rstrip("0").rstrip(".") if frac else str(whole)
    return "-" + text if k < 0 else text


@functools.lru_cache(maxsize=None)
def _grid_tokens(decimals: int, lo: float, hi: float, suffix: bytes) -> np.ndarray:
    """Object array: the token of grid value ``lo + i * 10**-decimals``, plus ``suffix``."""
    scale = 10 ** decimals
    if max(abs(lo), abs(hi)) >= 10 ** (7 - decimals):
        raise ValueError(f"grid {lo}..{hi} with {decimals} decimals needs more than 7 significant digits")
    return np.array([_grid_token(k, decimals).encode() + suffix
                     for k in range(round(lo * scale), round(hi * scale) + 1)], dtype=object)


def _lookup(values: np.ndarray, decimals: int, bounds: tuple[float, float], suffix: bytes, what: str) -> np.ndarray:
    k = np.rint(values * 10 ** decimals).astype(np.int64) - round(bounds[0] * 10 ** decimals)
    table = _grid_tokens(decimals, bounds[0], bounds[1], suffix)
    if k.size and (k.min() < 0 or k.max() >= len(table)):
        raise ValueError(f"synthetic NTU {what} outside {bounds}: {values.min():.3f} .. {values.max():.3f}")
    return table[k]


def pixel_grid(values: np.ndarray) -> np.ndarray:
    """Pixels on the 0.01 px grid :func:`skeleton_text` formats."""
    return np.rint(values * 10 ** _PIXEL_DECIMALS) / 10 ** _PIXEL_DECIMALS


def skeleton_text(xyz: np.ndarray, body_ids: list[int], crlf: bool = True) -> bytes:
    """A ``.skeleton`` file of (T, P, 25, 3) joints (metres, on the 0.1 mm grid), every body listed
    in every frame with the writer's defaults (tracked, unit orientation, no lean); depth and
    colour pixels are the writer's projections on the 0.01 px grid."""
    frames, people = xyz.shape[:2]
    eol = b"\r\n" if crlf else b"\n"
    depth = pixel_grid(project(xyz, 365.0, 256.0, 212.0))
    color = pixel_grid(project(xyz, 1060.0, 960.0, 540.0))
    tokens = np.empty((frames, people, NUM_JOINTS, 12), dtype=object)
    tokens[..., 0:3] = _lookup(xyz, _XYZ_DECIMALS, _XYZ_RANGE, b" ", "joints")
    tokens[..., 3:5] = _lookup(depth, _PIXEL_DECIMALS, _PIXEL_RANGE, b" ", "depth pixels")
    tokens[..., 5:7] = _lookup(color, _PIXEL_DECIMALS, _PIXEL_RANGE, b" ", "colour pixels")
    orient = np.array([[t.encode() + b" " for t in _ORIENT]] * NUM_JOINTS, dtype=object)
    orient[list(LEAF_JOINTS)] = b"0 "
    tokens[..., 7:11] = orient
    tokens[..., 11] = b"2" + eol
    header = np.array([f"{bid} 0 1 1 1 1 0 0 0 2".encode() + eol + f"{NUM_JOINTS}".encode() + eol
                       for bid in body_ids], dtype=object)
    blocks = np.empty((frames, 1 + people * (1 + NUM_JOINTS * 12)), dtype=object)
    blocks[:, 0] = str(people).encode() + eol
    per_body = np.empty((frames, people, 1 + NUM_JOINTS * 12), dtype=object)
    per_body[:, :, 0] = header
    per_body[:, :, 1:] = tokens.reshape(frames, people, -1)
    blocks[:, 1:] = per_body.reshape(frames, -1)
    return str(frames).encode() + eol + b"".join(blocks.ravel().tolist())


@functools.lru_cache(maxsize=None)
def bank_motion(kind: str, seed: int) -> mo.Motion:
    """The procedural clip (120 frames at 30 fps, SMPL-24) of a bank entry, made once per process."""
    return mo.generate(kind, _BANK_FRAMES, fps=30.0, seed=seed)


@functools.lru_cache(maxsize=None)
def _bank(kind: str, seed: int) -> np.ndarray:
    """(P, 120, 25, 3) Kinect-space joints of one procedural clip, made once per process."""
    return smpl_to_kinect25(bank_motion(kind, seed).joints.astype(np.float64))


def _kind(action: int) -> str:
    if action in MUTUAL:
        return "approach_handshake"
    singles = [k for k in NTU_ACTION if k != "approach_handshake"]
    return singles[action % len(singles)]


@dataclass(frozen=True)
class ClipSample:
    """One sample's bodies and where they come from in the motion bank (for writers of other
    modalities of the same sample, e.g. ``stages.synth.xpose_release``)."""

    xyz: np.ndarray  # (T, P, 25, 3) Kinect camera-space joints as written (0.1 mm grid)
    kind: str  # the bank motion's action kind
    bank_seed: int  # the bank motion's seed: bank_motion(kind, bank_seed)
    bank_time: np.ndarray  # (T,) float64 position of each clip frame in the bank clip (frames)

    @property
    def motion(self) -> mo.Motion:
        return bank_motion(self.kind, self.bank_seed)


def clip_sample(name: str, rng: np.random.Generator) -> ClipSample:
    """The bodies of one sample (:func:`clip_joints`) with their bank motion and frame positions."""
    action = int(name[-3:])
    kind, bank_seed = _kind(action), action % 3
    base = _bank(kind, bank_seed)
    frames = clip_frames(rng)
    if frames <= _BANK_FRAMES:
        start = int(rng.integers(0, _BANK_FRAMES - frames + 1))
        xyz = base[:, start:start + frames].copy()
        bank_time = np.arange(start, start + frames, dtype=np.float64)
    else:  # linear interpolation in time over the whole bank clip
        t = np.linspace(0, _BANK_FRAMES - 1, frames)
        i0 = np.floor(t).astype(int).clip(0, _BANK_FRAMES - 2)
        w = (t - i0)[None, :, None, None]
        xyz = base[:, i0] * (1 - w) + base[:, i0 + 1] * w
        bank_time = t
    if action not in MUTUAL:
        xyz = xyz[:1]
    centre = xyz[:, :, 0, :].mean(axis=(0, 1))
    xyz[..., 0] += rng.uniform(-0.5, 0.5) - centre[0]
    xyz[..., 2] += rng.uniform(2.8, 4.0) - centre[2]
    xyz[..., 2] += max(0.0, _MIN_DEPTH - xyz[..., 2].min())
    xyz += rng.normal(scale=0.002, size=xyz.shape)
    return ClipSample(np.round(np.transpose(xyz, (1, 0, 2, 3)), 4), kind, bank_seed, bank_time)


def clip_joints(name: str, rng: np.random.Generator) -> np.ndarray:
    """(T, P, 25, 3) joints of one sample: a window of a bank motion (or all of it, slowed down
    for a long clip), centred at its own place in the room, jittered, on the 0.1 mm grid."""
    return clip_sample(name, rng).xyz


def sample_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of the ``index``-th written name (:func:`chosen_samples`) at ``seed``."""
    return np.random.default_rng([seed, index])


def release_clip(names: list[str], index: int, seed: int) -> ClipSample:
    """What :func:`synth_ntu_release` writes for ``names[index]`` (``names`` = its chosen names)."""
    return clip_sample(names[index], sample_rng(seed, index))


def synth_ntu_release(root: Path, scale: float, seed: int = 0, release: str = "ntu120") -> dict[str, Any]:
    """``root/ntu``: the chosen samples' ``.skeleton`` files and the missing-skeleton list, of
    NTU-120 or (``release="ntu60"``: 56,880 names over setups 1-17, 302 missing) NTU-60."""
    folder = root / "ntu"
    folder.mkdir(parents=True, exist_ok=True)
    names, missing = chosen_samples(scale, seed, release)
    total = 0
    for i, name in enumerate(names):
        xyz = clip_joints(name, sample_rng(seed, i))
        data = skeleton_text(xyz, [BODY_ID + 17 * p for p in range(xyz.shape[1])])
        with open(folder / f"{name}.skeleton", "wb") as f:
            f.write(data)
        total += len(data)
    (folder / RELEASES[release].missing_list).write_text("".join(f"{n}\n" for n in missing))
    return {"folder": str(folder), "files": len(names), "missing": len(missing), "bytes": total}
