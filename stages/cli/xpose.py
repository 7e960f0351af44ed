"""``motionpipe xpose`` commands: ``smooth`` and ``refine-fingers`` on ``(N, T, 52, 3, 3)`` .npy files.

Heavy work happens in :mod:`stages.xpose.smoothing` and :mod:`stages.xpose.fingers`, imported inside
the commands. Outputs are written atomically (a temporary file in the same folder, then
``os.replace``).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from stages.cli import InputError
from stages.cli.datasets import load_npy

SMOOTH_MODES = ("released", "paper", "closed", "fidelity")
FINGER_MODES = ("released", "paper", "closed")


def _load_rotations(path: Path) -> Any:
    arr = load_npy(path)
    if arr.ndim != 5 or arr.shape[2:] != (52, 3, 3) or arr.dtype.kind != "f":
        raise InputError(f"{path}: expected float rotation matrices (N, T, 52, 3, 3), "
                         f"got {arr.dtype} {arr.shape}")
    return arr


def _load_valid(path: str | None, shape: tuple[int, int]) -> Any:
    """Validity mask from ``--lengths`` (N,) frame counts; all frames valid without it."""
    import numpy as np

    if path is None:
        return np.ones(shape, dtype=bool)
    p = Path(path)
    lengths = load_npy(p)
    N, T = shape
    if lengths.shape != (N,) or lengths.dtype.kind not in "iu":
        raise InputError(f"{p}: expected integer lengths of shape ({N},), got "
                         f"{getattr(lengths, 'dtype', '?')} {getattr(lengths, 'shape', '?')}")
    if len(lengths) and (lengths.min() < 0 or lengths.max() > T):
        raise InputError(f"{p}: lengths must lie in 0..{T}, got {lengths.min()}..{lengths.max()}")
    return np.arange(T)[None, :] < lengths[:, None]


def _check_finite(arr: Any, valid: Any, path: Path) -> None:
    import numpy as np

    bad = ~np.isfinite(arr[valid]).all(axis=(1, 2, 3))
    if bad.any():
        n, t = np.argwhere(valid)[np.flatnonzero(bad)[0]]
        raise InputError(f"{path}: non-finite rotation values in valid frames (first: sequence {n}, frame {t})")


def save_atomic(path: Path, arr: Any) -> None:
    """``np.save`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    import numpy as np

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.save(f, arr, allow_pickle=False)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def cmd_smooth(args: argparse.Namespace) -> int:
    import numpy as np

    from stages.xpose.smoothing import smooth

    path, out = Path(args.input), Path(args.output)
    R = _load_rotations(path)
    valid = _load_valid(args.lengths, R.shape[:2])
    _check_finite(R, np.ones_like(valid) if args.mode == "released" else valid, path)
    try:
        res = smooth(R, valid, mode=args.mode, iterations=args.iterations, batch_size=args.batch_size,
                     fidelity=args.fidelity, orthonormalise=not args.no_orthonormalise)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from None
    save_atomic(out, res.rotmats)
    j = res.jitter
    print(f"xpose smooth: mode={res.mode} N={R.shape[0]} T={R.shape[1]} "
          f"jitter body {j['body_before']:.4g}->{j['body_after']:.4g} "
          f"hand {j['hand_before']:.4g}->{j['hand_after']:.4g} -> {out}")
    return 0


def cmd_refine_fingers(args: argparse.Namespace) -> int:
    import numpy as np

    from stages.xpose.fingers import refine_fingers

    path, out = Path(args.input), Path(args.output)
    R = _load_rotations(path)
    valid = _load_valid(args.lengths, R.shape[:2])
    _check_finite(R, valid, path)
    axis_method = "released" if args.mode == "released" else args.axis_method
    try:
        res = refine_fingers(R, valid, mode=args.mode, axis_method=axis_method, scope=args.scope,
                             batch_size=args.batch_size)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from None
    save_atomic(out, res.rotmats)
    axes_note = ""
    if args.axes_out:
        axes = res.batch_axes[0] if len(res.batch_axes) == 1 else res.batch_axes
        save_atomic(Path(args.axes_out), np.ascontiguousarray(axes, dtype=np.float64))
        axes_note = f" axes {tuple(axes.shape)}" + (" (one row block per batch)" if axes.ndim == 3 else "")
        axes_note += f" -> {args.axes_out}"
    print(f"xpose refine-fingers: mode={res.mode} axis={res.meta['axis_method']} scope={res.meta['scope']} "
          f"N={R.shape[0]} frames={res.meta['refined_frames']} "
          f"geodesic_rms_deg mean={np.nanmean(res.geodesic_rms_deg):.3f} max={np.nanmax(res.geodesic_rms_deg):.3f} "
          f"fit_loss mean={np.nanmean(res.fit_loss):.3g} -> {out}{axes_note}")
    return 0


def register(sub: Any) -> None:
    """Add ``xpose smooth|refine-fingers|extract-frames`` (its entry of the ``stages.cli`` table) to ``sub``."""
    from stages.cli import add_command

    add_command(sub, "xpose")


def smooth_arguments(q: argparse.ArgumentParser) -> None:
    q.add_argument("input", metavar="IN.npy")
    q.add_argument("-o", "--output", required=True, metavar="OUT.npy")
    q.add_argument("--mode", choices=SMOOTH_MODES, default="closed",
                   help="closed (default; = paper to 1e-6, fast), paper (jaxopt), fidelity (with a data "
                        "term), released (the release's float32 loop, N-dependent step)")
    q.add_argument("--lengths", metavar="L.npy", help="(N,) valid frame counts; default: all frames valid "
                                                       "(released mode ignores it)")
    q.add_argument("--batch-size", type=int, metavar="N",
                   help="released: sequences per batch (default: all in one batch); refused where it diverges")
    q.add_argument("--iterations", type=int, default=100, help="diffusion steps (default 100)")
    q.add_argument("--fidelity", type=float, default=1.0, metavar="MU",
                   help="fidelity: data weight mu (default 1: same kernel variance as paper mode)")
    q.add_argument("--no-orthonormalise", action="store_true",
                   help="keep the smoothed, non-orthonormal matrices (paper/closed/fidelity)")


def refine_fingers_arguments(q: argparse.ArgumentParser) -> None:
    q.add_argument("input", metavar="IN.npy", help="(N, T, 52, 3, 3) smoothed rotation matrices")
    q.add_argument("-o", "--output", required=True, metavar="OUT.npy")
    q.add_argument("--mode", choices=FINGER_MODES, default="closed",
                   help="closed (default; exact angle), paper (jaxopt GD), released (the release: polar "
                        "median axis, batch-mean GD, last frame left as is)")
    q.add_argument("--scope", choices=["dataset", "batch"],
                   help="pool the median axes over all sequences (default) or per batch of --batch-size "
                        "(default for --mode released)")
    q.add_argument("--batch-size", type=int, default=100, metavar="N", help="batch scope size (default 100)")
    q.add_argument("--axis-method", choices=["robust", "released"], default="robust",
                   help="median axis method for paper/closed (released mode always uses 'released')")
    q.add_argument("--lengths", metavar="L.npy", help="(N,) valid frame counts; default: all frames valid")
    q.add_argument("--axes-out", metavar="AXES.npy",
                   help="write the median axes: (30, 3) for one pool, (B, 30, 3) for B > 1 batches")
