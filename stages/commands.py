"""Dataset commands of the ``motionpipe`` CLI: ``synth``, ``convert``, ``inspect`` and ``verify --shards``
(their arguments and ``cmd_*`` functions; the command table of ``stages.cli`` registers them), and
``register``, the ``motionpipe.commands`` entry point. Heavy imports happen inside the commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Callable

from pipeline.errors import MotionpipeError


class InputError(MotionpipeError):
    """A file given on the command line cannot be read; the message names it and why."""


def load_npy(path: Path) -> Any:
    """One ``.npy`` array given on the command line (no pickles); ``InputError`` naming the file."""
    import numpy as np

    if not Path(path).exists():
        raise InputError(f"{path}: no such file")
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable .npy file ({exc})") from None
    if not isinstance(arr, np.ndarray):
        raise InputError(f"{path}: expected one .npy array, got an archive")
    return arr


def _needs_index(path: Path, index: int | None, count: int) -> int:
    if index is None:
        raise InputError(f"{path}: holds {count} clips; pass --index N (0..{count - 1})")
    if not 0 <= index < count:
        raise InputError(f"{path}: --index {index} is out of range (0..{count - 1})")
    return index


def _read_ntu(path: Path, index: int | None) -> Any:
    from stages.readers.ntu import read_ntu

    return read_ntu(path)


def _read_humanact12(path: Path, index: int | None) -> Any:
    from stages.readers.humanact12 import read_raw_file

    return read_raw_file(path)


def _read_humanact12_pkl(path: Path, index: int | None) -> Any:
    from stages.readers.humanact12 import HumanAct12Poses

    poses = HumanAct12Poses(path)
    return poses.read(_needs_index(path, index, len(poses)))


def _read_uestc(path: Path, index: int | None) -> Any:
    from stages.readers.uestc import UESTCReader

    reader = UESTCReader(path.parent if path.is_file() else path)
    return reader.read(_needs_index(path, index, len(reader)))


def _read_h36m_expmap(path: Path, index: int | None, fk: str = "correct") -> Any:
    from stages.readers.h36m import read_h36m_expmap

    return read_h36m_expmap(path, fk=fk)


def _read_h36m_d3(path: Path, index: int | None) -> Any:
    from stages.readers.h36m_positions import read_d3_positions

    return read_d3_positions(path)


def _read_videopose3d(path: Path, index: int | None) -> Any:
    from stages.readers.h36m_positions import VideoPose3DPositions

    clips = VideoPose3DPositions(path)
    return clips.read(_needs_index(path, index, len(clips)))


def _read_amass(path: Path, index: int | None) -> Any:
    from stages.readers.amass import read_amass_npz

    return read_amass_npz(path)


# source name -> read(path, index) -> ClipRecord
READERS: dict[str, Callable[..., Any]] = {
    "ntu": _read_ntu, "humanact12": _read_humanact12, "humanact12-pkl": _read_humanact12_pkl, "uestc": _read_uestc,
    "h36m-expmap": _read_h36m_expmap, "h36m-d3": _read_h36m_d3, "videopose3d": _read_videopose3d,
    "amass": _read_amass,
}


def guess_source(path: Path) -> str:
    """The source of a raw file from its name (``--source`` overrides)."""
    if path.suffix == ".skeleton":
        return "ntu"
    if path.suffix == ".pkl" and "humanact12" in path.name.lower():
        return "humanact12-pkl"
    if path.is_dir() or path.name == "vibe_cache_refined.pkl":
        return "uestc"
    if path.suffix == ".npy":
        return "humanact12"
    if path.suffix == ".txt" and path.parent.name.startswith("S"):
        return "h36m-expmap"
    if path.suffix == ".cdf" or path.name.endswith(".cdf.mat"):
        return "h36m-d3"
    if path.name == "data_3d_h36m.npz":
        return "videopose3d"
    if path.suffix == ".npz":
        return "amass"
    raise InputError(f"{path}: cannot tell the source from the name; pass --source {{{','.join(READERS)}}}")


def read_clip(path: Path, source: str | None, index: int | None, fk: str | None = None) -> Any:
    from stages.readers.errors import ReaderError
    from stages.readers.uestc import DroppedClipError

    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    source = source or guess_source(path)
    try:
        extra = {"fk": fk} if fk is not None else {}
        if extra and source != "h36m-expmap":
            raise InputError(f"--fk applies to --source h36m-expmap only, not {source}")
        record = READERS[source](path, index, **extra)
    except (ReaderError, DroppedClipError) as exc:
        raise InputError(str(exc)) from None
    return record.validate()


def cmd_convert(args: argparse.Namespace) -> int:
    from schemas.clip import write_npz
    from schemas.skeletons import get_skeleton

    record = read_clip(Path(args.path), args.source, args.index, args.fk)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_npz(record, str(out), list(get_skeleton(record.skeleton).names))
    print(f"{out}: {record.clip_id}, {record.actors} actor(s) x {record.frames} frames x "
          f"{record.joints.shape[2]} joints at {record.fps:g} fps ({record.skeleton})")
    return 0


def summary(record: Any) -> dict[str, Any]:
    """What ``inspect`` prints about a clip."""
    import numpy as np

    joints = record.joints
    finite = np.isfinite(joints).all(axis=(-1, -2))
    extent = np.nanmax(joints, axis=(0, 1, 2)) - np.nanmin(joints, axis=(0, 1, 2)) if joints.size else []
    return {"clip_id": record.clip_id, "source": record.source, "skeleton": record.skeleton,
            "fps": record.fps, "frames": record.frames, "actors": record.actors, "joints": int(joints.shape[2]),
            "seconds": round(record.frames / record.fps, 3) if record.fps else None,
            "valid_frames_per_actor": [int(v) for v in record.valid.sum(axis=1)],
            "finite_frames_per_actor": [int(v) for v in finite.sum(axis=1)],
            "extent_m": [round(float(v), 3) for v in extent], "frame": record.frame,
            "labels": record.labels, "captions": record.captions, "source_meta": record.source_meta,
            "provenance": record.provenance, "channels": sorted(record.channels),
            "rotations": record.rotations is not None, "root": record.root is not None}


def load_converted(path: Path) -> Any:
    """A ``convert`` output back as a ClipRecord (no pickle)."""
    import numpy as np

    from schemas.clip import ClipRecord

    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["metadata"]))
        record = {k: z[k] for k in z.files if k not in ("metadata", "fps", "joint_names")}
    record["meta"] = meta
    return ClipRecord.from_record(record)


def _short(value: Any) -> Any:
    """A metadata value for the one-line listing: long lists and tables by their size."""
    if isinstance(value, list) and len(value) > 6:
        return f"[{len(value)} items]"
    if isinstance(value, dict) and len(json.dumps(value)) > 80:
        return f"{{{len(value)} keys}}"
    return value


def cmd_inspect(args: argparse.Namespace) -> int:
    path = Path(args.path)
    if path.suffix == ".npz" and args.source is None:
        try:
            record = load_converted(path)
        except (KeyError, ValueError, OSError) as exc:
            raise InputError(f"{path}: not a motionpipe clip file ({exc})") from None
    else:
        record = read_clip(path, args.source, args.index)
    info = summary(record)
    if args.json:
        print(json.dumps(info, indent=2, sort_keys=True))
        return 0
    print(f"{info['clip_id']}  ({info['source']}, skeleton {info['skeleton']}, frame {info['frame']})")
    print(f"  {info['actors']} actor(s) x {info['frames']} frames x {info['joints']} joints at {info['fps']:g} fps"
          f" = {info['seconds']} s")
    print(f"  valid frames per actor: {info['valid_frames_per_actor']}; extent (m): {info['extent_m']}")
    for label in info["labels"]:
        print(f"  label {label['space']}: {label['id']} {label['name']}")
    for cap in info["captions"][:5]:
        print(f"  caption [{cap['start']}-{cap['end']} s]: {cap['text']}")
    if info["source_meta"]:
        print("  " + ", ".join(f"{k}={_short(v)}" for k, v in sorted(info["source_meta"].items())))
    prov = info["provenance"]
    if prov:
        print(f"  from {prov.get('path')} (sha256 {str(prov.get('digest', ''))[:16]}), frames {prov.get('frame_range')}")
    if info["channels"]:
        print(f"  channels: {', '.join(info['channels'])}")
    return 0


def cmd_synth(args: argparse.Namespace) -> int:
    from stages.synth.datasets import SOURCES, synthesize

    sources = args.sources or list(SOURCES)
    if args.scale is not None:
        return _synth_release(args, sources)
    if args.ntu60:
        raise InputError("--ntu60 goes with --scale (the --clips sets name their own samples)")
    try:
        written = synthesize(Path(args.out), sources, args.clips, args.seed, quirks=args.quirks)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    for source, info in written.items():
        print(f"{source}: " + ", ".join(f"{k}={v}" for k, v in info.items() if not isinstance(v, (list, dict))))
    return 0


# Sources `synth --scale` writes at release shape, in writing order; amass, babel and humanml3d
# are one writer (BABEL and the HumanML3D index annotate the AMASS files it writes).
RELEASE_SHAPED = ("ntu", "humanact12", "uestc", "h36m", "amass", "babel", "humanml3d", "expose")
_AMASS_FAMILY = ("amass", "babel", "humanml3d")


def _synth_release(args: argparse.Namespace, sources: list[str]) -> int:
    """``synth --scale F``: release-shaped synthetic sources at fraction F of each release."""
    import time

    other = [s for s in sources if s not in RELEASE_SHAPED]
    if other or not args.sources:
        raise InputError(f"synth --scale: release-shaped data exists for {', '.join(RELEASE_SHAPED)} so far "
                         f"(asked for {', '.join(other or sources)}); pass --sources with those, or --clips N "
                         f"without --scale")
    if args.quirks:
        raise InputError("synth --scale writes the release's shape (its missing-skeleton list included); "
                         "--quirks is for the --clips sets")
    if args.ntu60 and "expose" in sources:
        raise InputError("synth --scale --ntu60: the expose writer follows NTU-120's names; leave out one of them")
    from stages.synth.amass_release import synth_amass_release
    from stages.synth.h36m_writer import synth_h36m_release
    from stages.synth.humanact12_release import synth_humanact12_release
    from stages.synth.ntu_release import synth_ntu_release
    from stages.synth.uestc_release import synth_uestc_release
    from stages.synth.xpose_release import synth_expose_release

    out = Path(args.out)

    def amass_family(root: Path, scale: float, seed: int) -> dict:
        # HumanML3D's index also lists the HumanAct12 clips written just before, when there are any.
        names = sorted(p.name for p in (root / "humanact12").glob("*.npy")) if "humanact12" in sources else []
        return synth_amass_release(root, scale, seed, humanact12_names=names)

    def ntu(root: Path, scale: float, seed: int) -> dict:
        return synth_ntu_release(root, scale, seed, release="ntu60" if args.ntu60 else "ntu120")

    writers = {"ntu": ntu, "humanact12": synth_humanact12_release, "uestc": synth_uestc_release,
               "h36m": synth_h36m_release, "amass": amass_family, "expose": synth_expose_release}
    wanted = [s for s in RELEASE_SHAPED if s in sources]
    if any(s in _AMASS_FAMILY for s in wanted):
        wanted = [s for s in wanted if s not in _AMASS_FAMILY] + ["amass"]
    for source in wanted:
        start = time.perf_counter()
        try:
            info = writers[source](out, args.scale, args.seed)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        rate = info["bytes"] / max(time.perf_counter() - start, 1e-9) / 1e6
        label = {"amass": "amass + babel + humanml3d", "expose": "expose (of the ntu names at this scale)"}.get(
            source, source)
        print(f"{label}: " + ", ".join(f"{k}={v}" for k, v in info.items()) + f" ({rate:.1f} MB/s)")
    return 0


def register(sub: Any) -> None:
    """The ``motionpipe.commands`` entry point (pyproject.toml): the command table of ``stages.cli``."""
    from stages.cli import register as register_table

    register_table(sub)


def synth_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--clips", type=int, default=12, help="clips per source (default 12)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sources", nargs="+", metavar="SOURCE",
                   help="default: all (humanact12 uestc ntu amass babel humanml3d h36m); also xpose "
                        "(ExPose outputs, Kinect files, videos; under OUT/xpose)")
    p.add_argument("--quirks", action="store_true",
                   help="include the real files' quirks (CRLF, empty frames, spurious bodies, NaN/zero rows, "
                        "truncated files)")
    p.add_argument("--scale", type=float, metavar="F",
                   help="release-shaped data at fraction F of each release (ntu, humanact12, uestc, h36m, amass "
                        "with babel and humanml3d, expose: the release's names, class shares, lengths and body "
                        "counts; docs/scale.md)")
    p.add_argument("--ntu60", action="store_true",
                   help="with --scale: NTU-60's 56,880 names (setups 1-17) instead of NTU-120's 114,480")


def convert_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--source", required=True, choices=sorted(READERS))
    p.add_argument("path", help="the raw file (or, for uestc, the dataset folder)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.npz")
    p.add_argument("--index", type=int, help="entry of a multi-clip file (humanact12-pkl, uestc, videopose3d)")
    p.add_argument("--fk", choices=["correct", "martinez"],
                   help="h36m-expmap: correct forward kinematics (default) or the Martinez reference's, quirks included")


def inspect_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("path")
    p.add_argument("--source", choices=sorted(READERS), help="read PATH with this reader")
    p.add_argument("--index", type=int)
    p.add_argument("--json", action="store_true")


def shards_arguments(verify: argparse.ArgumentParser) -> None:
    """``motionpipe verify --shards DIR`` (a verify extension of the engine, see ``stages.cli``)."""
    verify.add_argument("--shards", action="append", metavar="DIR",
                        help="also check an exported shard set (sha256, sizes, indexes) against its shards.json; "
                             "without a workspace only the shard sets are checked")


def verify_shards(args: argparse.Namespace) -> int | None:
    """Check each ``--shards`` folder against its shards.json; 1 if any has problems (None without ``--shards``)."""
    if not args.shards:
        return None
    from stages.shards.format import verify_shard_set

    rc = 0
    for folder in args.shards:
        problems = verify_shard_set(Path(folder))
        for line in problems:
            print(line)
        print(f"{folder}: " + ("shard set OK" if not problems else f"{len(problems)} problem(s)"))
        rc = rc or (1 if problems else 0)
    return rc
