"""``motionpipe preview CLIP_ID [-o FILE] [--format mp4|gif|webp|png|exr] [--stage STAGE] ...``

CLIP_ID is looked up in the workspace (``-C``) among the outputs of its canonical-clip stages
(schema ``clip``): the stages of the workspace's own DAG first, then those of ``SEARCH_DAGS``, each
in DAG order; the first stage holding the id wins (``--stage`` picks one). CLIP_ID may also be a
``.npy`` joints file ((T, J, 3) or (P, T, J, 3)) or a ``motionpipe convert`` ``.npz``.
"""

from __future__ import annotations

import argparse
import difflib
import re
from pathlib import Path
from typing import Any

from stages.cli import InputError

SEARCH_DAGS = ("sources", "humanml3d", "ntu_xpose", "humanact12_xpose")
FORMATS = ("mp4", "gif", "webp", "png", "exr")


def clip_stages(ws: Any) -> list[str]:
    """Canonical-clip stages to search, in the documented order (duplicates dropped)."""
    from pipeline.dag import load_dag
    from stages.steps.previews import by_class

    specs = ([ws.config.dag] if ws.config.dag else []) + [d for d in SEARCH_DAGS if d != ws.config.dag]
    ws.import_paths()
    seen: list[str] = []
    for spec in specs:
        for st in load_dag(spec).stages:
            keyed = st.family is by_class  # the previews' re-keyed copies
            if st.output.name == "clip" and not keyed and st.name not in seen:
                seen.append(st.name)
    return seen


def find_clip(ws: Any, clip_id: str, stage: str | None = None) -> tuple[str, dict]:
    """(stage, record) of ``clip_id``; ``InputError`` with close matches when no stage has it."""
    manifest = ws.manifest(readonly=True)
    try:
        stages = [stage] if stage else clip_stages(ws)
        known: dict[str, list[str]] = {}
        for name in stages:
            outputs = manifest.outputs(name)
            if clip_id in outputs:
                from pipeline.codec import decode

                return name, decode(ws.blobs.get(outputs[clip_id]))
            known[name] = list(outputs)
    finally:
        manifest.close()
    if stage and not known[stage]:
        note = ws.stage_note(stage)
        if note:
            raise InputError(f"stage {stage!r} has no outputs in {ws.config.path}: {note}")
        raise InputError(f"stage {stage!r} has no outputs in {ws.config.path} (run it first, or check the name)")
    every = sorted({c for ids in known.values() for c in ids})
    close = difflib.get_close_matches(clip_id, every, n=5, cutoff=0.5)
    close += [c for c in every if clip_id.lower() in c.lower() and c not in close][: 5 - len(close)]
    listed = ", ".join(stages[:6]) + (", ..." if len(stages) > 6 else "")
    where = f"stage {stage}" if stage else f"{len(stages)} clip stages ({listed})"
    hint = f"; close matches: {', '.join(close)}" if close else ""
    raise InputError(f"no clip {clip_id!r} in {where} of {ws.config.path}{hint}")


def load_view(args: argparse.Namespace):
    """The ClipView of CLIP_ID: a file path or a clip of the workspace."""
    from stages.preview import clip_view, view_from_joints

    path = Path(args.clip)
    if args.clip.endswith(".npy"):
        from stages.cli.datasets import load_npy

        try:
            return view_from_joints(load_npy(path), clip_id=path.stem, skeleton=args.skeleton, fps=args.fps or 20.0,
                                    frame=args.frame)
        except ValueError as exc:
            raise InputError(f"{path}: {exc}") from None
    if args.clip.endswith(".npz") and path.exists():
        from stages.cli.datasets import load_converted

        try:
            return clip_view(load_converted(path).to_record(), args.label_space)
        except (KeyError, ValueError, OSError) as exc:
            raise InputError(f"{path}: not a motionpipe clip file ({exc})") from None
    from pipeline.workspace import Workspace

    ws = Workspace.open(args.workspace)
    _, record = find_clip(ws, args.clip, args.stage)
    return clip_view(record, args.label_space)


def _format(args: argparse.Namespace) -> str:
    if args.format:
        return args.format
    suffix = Path(args.output).suffix.lower().lstrip(".") if args.output else ""
    return suffix if suffix in FORMATS else "gif"


def cmd_preview(args: argparse.Namespace) -> int:
    import numpy as np

    from stages.preview import frames_digest, render_view, select_frames
    from stages.preview.writers import contact_sheet, encode_animation, sheet_indices, write_exr, write_mp4, write_png
    from stages.steps.previews import parse_size

    fmt = _format(args)
    try:
        width, height = parse_size(args.size)
    except ValueError as exc:
        raise InputError(f"--size: {exc}") from None
    view = load_view(args)
    if view.frames == 0:
        raise InputError(f"{view.clip_id}: the clip has no frames")
    sheet = fmt in ("png", "exr")
    limit = 0 if sheet else (args.frames if args.frames else (60 if fmt in ("gif", "webp") else 0))
    idx = select_frames(view.frames, limit, args.stride)
    stride = int(idx[1] - idx[0]) if len(idx) > 1 else 1
    fps = args.fps or view.fps / stride
    if sheet:
        idx = idx[sheet_indices(len(idx), args.frames or 8)]
    rendered = render_view(view, width, height, indices=idx, camera_kind=args.camera, with_depth=fmt == "exr")
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", view.clip_id or "preview").strip("_") or "preview"
    out = Path(args.output or f"{safe}.{fmt}")
    out.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "mp4":
        write_mp4(out, rendered.frames, fps)
    elif fmt in ("gif", "webp"):
        out.write_bytes(encode_animation(rendered.frames, fps, fmt))
    elif fmt == "png":
        write_png(out, contact_sheet(rendered.frames, columns=args.columns))
    else:
        depth = contact_sheet(rendered.depth, columns=args.columns, fill=np.inf)
        write_exr(out, contact_sheet(rendered.frames, columns=args.columns), depth)
    print(f"{out}: {view.clip_id} ({view.skeleton or 'no skeleton'}, {view.joints.shape[1]} actor(s)), "
          f"{len(idx)} of {view.frames} frames, {width}x{height}, {fmt}"
          + ("" if sheet else f" at {fps:g} fps") + f"; frames sha256 {frames_digest(rendered.frames)[:16]}")
    return 0


def preview_arguments(p: argparse.ArgumentParser) -> None:
    """``motionpipe preview``."""
    p.add_argument("clip", metavar="CLIP_ID", help="a clip id of the workspace, or a .npy joints file / convert .npz")
    p.add_argument("-o", "--output", metavar="FILE", help="default: CLIP_ID.FORMAT in the current folder")
    p.add_argument("--format", choices=FORMATS, help="default: from FILE's suffix, else gif")
    p.add_argument("--stage", help="the stage whose outputs hold CLIP_ID (default: search the clip stages)")
    p.add_argument("--frames", type=int, default=0,
                   help="png/exr: frames on the sheet (default 8); mp4/gif/webp: at most N frames "
                        "(default: all for mp4, 60 for gif/webp)")
    p.add_argument("--stride", type=int, default=0, help="every N-th frame (default: what --frames needs)")
    p.add_argument("--size", default="320x240", metavar="WxH", help="frame size in pixels (default 320x240)")
    p.add_argument("--fps", type=float, default=0.0, help="playback rate (default: the clip's, over the stride)")
    p.add_argument("--columns", type=int, default=4, help="png/exr: sheet columns (default 4)")
    p.add_argument("--camera", choices=["pinhole", "ortho"], default="pinhole")
    p.add_argument("--label-space", default="", help="which label to print (default: the clip's first)")
    p.add_argument("--skeleton", help=".npy input: skeleton id (default: guessed from the joint count)")
    p.add_argument("--frame", default="canonical",
                   help=".npy input: its coordinate frame (canonical, z_up, kinect_camera, humanml3d, ...)")
