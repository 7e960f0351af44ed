"""Errors the engine reports to users as one clear line (no traceback)."""


class MotionpipeError(Exception):
    """Base class of every error the CLI prints as a single line and exits on."""

    exit_code = 2


class ConfigError(MotionpipeError):
    """`pipeline.toml` (or a DAG's wiring) is invalid; the message names the key and file."""


class DagError(MotionpipeError):
    """A DAG is wired wrongly: unknown input, cycle, duplicate stage name."""


class SchemaError(MotionpipeError):
    """A value does not match its declared schema; the message names the field."""


class StoreLockedError(MotionpipeError):
    """Another process holds the store's run lock."""

    exit_code = 3


class SourceError(MotionpipeError):
    """A source tree cannot be scanned (duplicate clip ids, unreadable file)."""


class StoreError(MotionpipeError):
    """The blob store cannot be reached or refused an operation (not a fault of any clip)."""
