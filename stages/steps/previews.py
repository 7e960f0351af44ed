"""``preview`` stages: one skeleton preview (animated GIF + PNG contact sheet) per action class.

Two stages per clip stage (``preview_stages``), because ``group_by`` sees clip ids only and a
record's class lives in its labels:

* ``<name>_classes`` (expand): each canonical clip under the id ``<class key>/<clip id>``, the
  record itself unchanged (the same bytes, so the store keeps one blob).
* ``<name>`` (group, ``group_by`` on the id prefix): one unit per class key, e.g.
  ``class-001-walk``; it renders the first clip (sorted id) of the class. A new or changed clip
  reruns its own class only.

The class is the record's label in ``[params.<name>_classes] label_space`` (default: its first
label); a clip without one goes to ``class-none``. docs/previews.md has the figures.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline import Input, family
from schemas.clip import CLIP_SCHEMA
from schemas.preview import PREVIEW

NO_CLASS = "class-none"


@dataclass(frozen=True)
class ClassParams:
    label_space: str = ""  # "" = each clip's first label


@dataclass(frozen=True)
class PreviewParams:
    size: str = "320x240"  # WxH pixels
    frames: int = 8  # frames on the contact sheet
    columns: int = 4  # contact sheet columns
    fps: float = 0.0  # GIF rate; 0 = the clip's rate over the stride (real time)
    max_frames: int = 60  # GIF frames at most (the stride grows to fit)
    stride: int = 0  # every stride-th frame; 0 = the smallest stride giving <= max_frames


def class_key(label: dict[str, Any] | None) -> str:
    """A filesystem-safe key for a label: ``class-003-walk`` (``class-none`` without one)."""
    if not label:
        return NO_CLASS
    ident = label.get("id")
    ident = f"{ident:03d}" if isinstance(ident, int) else re.sub(r"[^a-z0-9]+", "-", str(ident).lower()).strip("-")
    slug = re.sub(r"[^a-z0-9]+", "-", str(label.get("name", "")).lower()).strip("-")[:40]
    return "-".join(p for p in ("class", ident, slug) if p)


def _label(labels: list[dict[str, Any]], space: str) -> dict[str, Any] | None:
    return next((lab for lab in labels if not space or lab.get("space") == space), None)


@family(version="1", params=ClassParams, output=CLIP_SCHEMA, expand=True)
def by_class(clip: dict, clip_id: str, params: ClassParams) -> dict:
    """The clip under ``<class key>/<clip id>``."""
    return {f"{class_key(_label(clip['meta'].get('labels') or [], params.label_space))}/{clip_id}": clip}


def class_groups(clip_ids: list[str], params: PreviewParams) -> dict[str, list[str]]:
    """``<class key>/<clip id>`` ids grouped by class key."""
    groups: dict[str, list[str]] = {}
    for cid in clip_ids:
        groups.setdefault(cid.split("/", 1)[0], []).append(cid)
    return groups


def parse_size(text: str) -> tuple[int, int]:
    """``"320x240"`` -> (320, 240); ValueError naming the value otherwise."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not match or not (16 <= int(match[1]) <= 4096 and 16 <= int(match[2]) <= 4096):
        raise ValueError(f"size must be WxH with 16..4096 pixels a side (e.g. 320x240), got {text!r}")
    return int(match[1]), int(match[2])


def render_preview(record: dict, params: PreviewParams, label_space: str = "") -> dict:
    """The preview record of one clip (``schemas.preview``): GIF, contact sheet and meta."""
    from stages.preview import clip_view, frames_digest, render_view, select_frames
    from stages.preview.writers import contact_sheet, encode_gif, png_bytes, sheet_indices

    width, height = parse_size(params.size)
    view = clip_view(record, label_space)
    idx = select_frames(view.frames, params.max_frames, params.stride)
    if len(idx) == 0:
        raise ValueError(f"{view.clip_id}: the clip has no frames to preview")
    stride = int(idx[1] - idx[0]) if len(idx) > 1 else 1
    fps = params.fps if params.fps > 0 else view.fps / stride
    frames = render_view(view, width, height, indices=idx).frames
    picks = sheet_indices(len(idx), params.frames)
    sheet = contact_sheet(frames[picks], columns=params.columns)
    meta = record["meta"]
    label = _label(meta.get("labels") or [], label_space)
    return {"gif": np.frombuffer(encode_gif(frames, fps), np.uint8).copy(),
            "sheet_png": np.frombuffer(png_bytes(sheet), np.uint8).copy(),
            "meta": {"clip": view.clip_id, "label": label.get("name") if label else None,
                     "class_id": label.get("id") if label else None,
                     "label_space": label.get("space") if label else None, "source": view.source,
                     "skeleton": view.skeleton, "frames": int(len(idx)), "clip_frames": view.frames,
                     "frame_indices": [int(i) for i in idx], "sheet_frames": [int(idx[i]) for i in picks],
                     "stride": stride, "fps": float(fps), "width": width, "height": height,
                     "sha256": frames_digest(frames)}}


@family(version="1", params=PreviewParams, output=PREVIEW, granularity="group", group_by=class_groups)
def preview_class(clips, group_id: str, params: PreviewParams) -> dict:
    """Render the first clip (sorted id) of the class ``group_id``."""
    first = min(clips)
    record = clips[first]
    labels = record["meta"].get("labels") or []
    space = next((lab.get("space", "") for lab in labels if class_key(lab) == group_id), "")
    out = render_preview(record, params, space)
    out["meta"].update(class_key=group_id, clips_in_class=len(clips))
    return out


def preview_stages(name: str, clips: str) -> list:
    """``<name>_classes`` (an instance of :func:`by_class`) and ``<name>`` (of :func:`preview_class`)
    over the canonical clips of stage ``clips``."""
    keyed = by_class.instance(f"{name}_classes", inputs={"clip": Input(clips)})
    return [keyed, preview_class.instance(name, inputs={"clips": Input(keyed.name)})]
