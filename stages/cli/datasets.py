"""Dataset commands of the ``motionpipe`` CLI: ``synth``, ``convert``, ``inspect`` and ``verify --shards``
(their arguments and ``cmd_*`` functions; the command table of ``stages.cli`` registers them), and
``register``, the ``motionpipe.commands`` entry point. Heavy imports happen inside the commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from stages.cli import InputError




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


class ChoicesWithAliases(list):
    """An argparse ``choices`` that also accepts ``aliases`` (deprecated names) without listing
    them in ``--help`` or in the "invalid choice" message."""

    def __init__(self, names: list[str], aliases: list[str]):
        super().__init__(names)
        self.aliases = frozenset(aliases)

    def __contains__(self, name: object) -> bool:
        return super().__contains__(name) or name in self.aliases


def readers() -> dict[str, Any]:
    """Every dataset's ``--source`` readers by name (stages/datasets, ``Reader``)."""
    from stages.datasets.catalogue import readers as catalogue_readers

    return catalogue_readers()


def guess_source(path: Path) -> str:
    """The source of a raw file from its name (``--source`` overrides)."""
    from stages.datasets.catalogue import guess_reader

    name = guess_reader(path)
    if name is None:
        raise InputError(f"{path}: cannot tell the source from the name; pass --source {{{','.join(readers())}}}")
    return name


def read_clip(path: Path, source: str | None, index: int | None, fk: str | None = None) -> Any:
    from stages.datasets import IndexChoiceError
    from stages.readers.errors import ReaderError
    from stages.readers.uestc import DroppedClipError

    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    source = source or guess_source(path)
    reader = readers()[source]
    try:
        extra = {"fk": fk} if fk is not None else {}
        if extra and "fk" not in reader.options:
            takes = [name for name, r in readers().items() if "fk" in r.options]
            raise InputError(f"--fk applies to --source {', '.join(takes)} only, not {source}")
        record = reader.read(path, index, **extra)
    except (ReaderError, DroppedClipError, IndexChoiceError) as exc:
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


def _synth_sources(names: list[str] | None, release: bool = False) -> list[str]:
    """The ``--sources`` asked for (default: every writer not written on request only), with a
    deprecated name of a ``--clips`` set replaced by its new one and a warning saying so."""
    import sys

    from stages.datasets.catalogue import DEPRECATED_SYNTH_NAMES, synth_names

    if not names:
        return synth_names()
    if release:  # the old names never were release writers
        return list(names)
    out = []
    for name in names:
        new = DEPRECATED_SYNTH_NAMES.get(name)
        if new is not None:
            print(f"warning: synth --sources {name} is now {new}; the old name goes in the next release",
                  file=sys.stderr)
        out.append(new or name)
    return out


def cmd_synth(args: argparse.Namespace) -> int:
    from stages.datasets.catalogue import synthesize

    sources = _synth_sources(args.sources, release=args.scale is not None)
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


def _synth_release(args: argparse.Namespace, sources: list[str]) -> int:
    """``synth --scale F``: release-shaped synthetic sources at fraction F of each release."""
    import time

    from stages.datasets import resolve
    from stages.datasets.catalogue import synth_order

    order = [ds for ds in synth_order() if ds.synth.release or ds.synth.release_by]
    shaped = [ds.name for ds in order]
    other = [s for s in sources if s not in shaped]
    if other or not args.sources:
        raise InputError(f"synth --scale: release-shaped data exists for {', '.join(shaped)} so far "
                         f"(asked for {', '.join(other or sources)}); pass --sources with those, or --clips N "
                         f"without --scale")
    if args.quirks:
        raise InputError("synth --scale writes the release's shape (its missing-skeleton list included); "
                         "--quirks is for the --clips sets")
    if args.ntu60 and "expose" in sources:
        raise InputError("synth --scale --ntu60: the expose writer follows NTU-120's names; leave out one of them")
    # One writer per release: BABEL and the HumanML3D index come with AMASS's (``release_by``).
    writers = [ds for ds in order if ds.synth.release and (
        ds.name in sources or any(o.synth.release_by == ds.name and o.name in sources for o in order))]
    out = Path(args.out)
    options = {"ntu60": args.ntu60, "sources": sources}
    for ds in writers:
        start = time.perf_counter()
        try:
            info = resolve(ds.synth.release)(out, args.scale, args.seed, options=options)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        rate = info["bytes"] / max(time.perf_counter() - start, 1e-9) / 1e6
        joined = [o.name for o in order if o.synth.release_by == ds.name]
        label = ds.name + (f" + {' + '.join(joined)}" if joined else "") + (
            " (of the ntu names at this scale)" if ds.name == "expose" else "")
        print(f"{label}: " + ", ".join(f"{k}={v}" for k, v in info.items()) + f" ({rate:.1f} MB/s)")
    return 0


def synth_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--clips", type=int, default=12, help="clips per source (default 12)")
    p.add_argument("--seed", type=int, default=0)
    from stages.datasets.catalogue import DEPRECATED_SYNTH_NAMES, synth_names

    # The command table fills this parser only when synth parses or prints its help.
    p.add_argument("--sources", nargs="+", metavar="SOURCE",
                   choices=ChoicesWithAliases(synth_names(extra=True), list(DEPRECATED_SYNTH_NAMES)),
                   help="of %(choices)s; default: all but expose (ExPose outputs, Kinect files, videos; under "
                        "OUT/xpose), which is written when named")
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
    p.add_argument("--source", required=True, choices=sorted(readers()))
    p.add_argument("path", help="the raw file (or, for uestc, the dataset folder)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.npz")
    p.add_argument("--index", type=int, help="entry of a multi-clip file (humanact12-pkl, uestc, videopose3d)")
    p.add_argument("--fk", choices=["correct", "martinez"],
                   help="h36m-expmap: correct forward kinematics (default) or the Martinez reference's, quirks included")


def inspect_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("path")
    p.add_argument("--source", choices=sorted(readers()), help="read PATH with this reader")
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
