"""The report's error: it cannot be made (no manifest, an unknown clip, an unreadable output)."""

from pipeline.errors import MotionpipeError


class ReportError(MotionpipeError):
    """The report cannot be made (no manifest, an unknown clip, an unreadable output)."""
