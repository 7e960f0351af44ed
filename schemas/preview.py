"""Skeleton previews, one per class (``stages.steps.previews``; docs/previews.md).

* ``gif``       (N,) uint8: the animated GIF's bytes
* ``sheet_png`` (N,) uint8: a contact sheet of evenly spaced frames, PNG bytes
* ``meta``      clip, label, class_id, class_key, label_space, source, skeleton, frames (rendered),
  clip_frames, frame_indices, sheet_frames, stride, fps, width, height, sha256 (of the rendered
  frames, ``stages.preview.render.frames_digest``), clips_in_class

The HTML report embeds the ``gif`` of every output of a stage whose schema is named ``preview``.
"""

from pipeline.schema import Array, Json, Schema

PREVIEW = Schema(name="preview", version="1",
                 fields={"gif": Array("uint8", (None,)), "sheet_png": Array("uint8", (None,)), "meta": Json()})
