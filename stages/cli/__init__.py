"""The command table: every ``motionpipe`` command this project adds to the engine's CLI.

``COMMANDS`` lists them in help order; ``VERIFY_CHECKS`` the checks added to the engine's ``verify``
(``pipeline.cli.add_verify_extension``). ``register`` adds both to the engine's parser; it is the
``motionpipe.commands`` entry point (pyproject.toml). A command's module is
imported only when that command parses its arguments or prints its help, so ``motionpipe --help``
imports none of them; this module is the only one that creates (sub-)parsers.
"""

from __future__ import annotations

import argparse
import importlib
from dataclasses import dataclass
from typing import Any, Callable, Union

from pipeline.errors import MotionpipeError


class InputError(MotionpipeError):
    """What a command was given cannot be used (a file, an option); the message names it and why."""


@dataclass(frozen=True)
class Command:
    """``motionpipe NAME``: ``module.<arguments>(parser)`` adds its arguments, ``module.<run>(args)`` runs it."""

    name: str
    module: str
    help: str
    arguments: str
    run: str


@dataclass(frozen=True)
class Group:
    """``motionpipe NAME SUB``: one of ``commands``, whose name lands in ``args.<dest>``."""

    name: str
    help: str
    dest: str
    commands: tuple[Command, ...]
    metavar: str = "COMMAND"


@dataclass(frozen=True)
class VerifyCheck:
    """A ``verify`` extension: ``module.<arguments>(verify_parser)``, ``module.<run>(args) -> int | None``."""

    module: str
    arguments: str
    run: str


Entry = Union[Command, Group]

COMMANDS: tuple[Entry, ...] = (
    Command("synth", "stages.cli.datasets", "write synthetic raw datasets in each source's native format",
            "synth_arguments", "cmd_synth"),
    Command("convert", "stages.cli.datasets", "convert one raw dataset file to a canonical clip .npz",
            "convert_arguments", "cmd_convert"),
    Command("inspect", "stages.cli.datasets", "summarise a raw file or a converted .npz", "inspect_arguments",
            "cmd_inspect"),
    Command("features", "stages.cli.humanml3d",
            "HumanML3D 263-dim features of one joints file, or joints back from them", "features_arguments",
            "cmd_features"),
    Command("export", "stages.cli.humanml3d", "write a dataset layout from the workspace's outputs",
            "export_arguments", "cmd_export"),
    Command("validate", "stages.cli.humanml3d",
            "re-read an exported layout as the training loaders do; list every problem", "validate_arguments",
            "cmd_validate"),
    Group("xpose", "ExPose refinement steps on single files: smooth, refine-fingers, extract-frames",
          "xpose_command", (
              Command("smooth", "stages.cli.xpose", "smooth (N, T, 52, 3, 3) rotation matrices over time",
                      "smooth_arguments", "cmd_smooth"),
              Command("refine-fingers", "stages.cli.xpose", "single-axis refinement of the 30 hand joints 22..51",
                      "refine_fingers_arguments", "cmd_refine_fingers"),
              Command("extract-frames", "stages.xpose.frames",
                      "extract every N-th video frame (and Kinect crop boxes) for ExPose",
                      "extract_frames_arguments", "cmd_extract_frames"),
          )),
    Group("models", "neural models: parameter summaries", "models_command", (
        Command("summary", "stages.models.summary", "parameter counts and configuration of a model preset",
                "summary_arguments", "cmd_summary"),
    )),
    Group("train", "train models on shard folders (T2M-GPT VQ-VAE, codes, GPT; UM-CVAE; DSAG)", "train_command", (
        Command("t2mgpt-vq", "stages.cli.training", "train the T2M-GPT VQ-VAE on an hml263 shard folder",
                "vq_arguments", "cmd_vq"),
        Command("t2mgpt-codes", "stages.cli.training", "tokenise an hml263 shard folder into a code shard folder",
                "codes_arguments", "cmd_codes"),
        Command("t2mgpt-gpt", "stages.cli.training", "train the T2M-GPT transformer on a code shard folder",
                "gpt_arguments", "cmd_gpt"),
        Command("umcvae", "stages.cli.training", "train UM-CVAE on an actor_* shard folder (ACTOR representation)",
                "umcvae_arguments", "cmd_action_model"),
        Command("dsag", "stages.cli.training", "train DSAG on a dsag / dsag_ha12 shard folder",
                "dsag_arguments", "cmd_action_model"),
    ), metavar="MODEL"),
    Command("sample", "stages.cli.sample", "generate motion from a trained model (t2mgpt, umcvae, dsag)",
            "sample_arguments", "cmd_sample"),
    Command("eval", "stages.cli.evaluation",
            "evaluate a trained model (umcvae, dsag: action protocol; t2mgpt) -> metrics JSON",
            "eval_arguments", "cmd_eval"),
    Command("report", "stages.cli.report", "write a static HTML report of the workspace (sources, quarantine, "
            "stages, shards, previews, evaluation, lineage)", "report_arguments", "cmd_report"),
    Command("preview", "stages.cli.preview", "render a clip's skeleton animation (mp4, gif, webp) or a contact "
            "sheet (png, exr with depth)", "preview_arguments", "cmd_preview"),
)

# `verify --shards DIR`: exported shard sets against their shards.json
VERIFY_CHECKS: tuple[VerifyCheck, ...] = (VerifyCheck("stages.cli.datasets", "shards_arguments", "verify_shards"),)


def register(sub: Any) -> None:
    """Add every command of ``COMMANDS`` and every ``VERIFY_CHECKS`` extension to the engine's subparsers."""
    from pipeline.cli import VerifyExtension, add_verify_extension

    for entry in COMMANDS:
        _add(sub, entry)
    for check in VERIFY_CHECKS:
        add_verify_extension(sub, VerifyExtension(add_arguments=_function(check.module, check.arguments),
                                                  run=_function(check.module, check.run)))


def add_command(sub: Any, *path: str) -> None:
    """Add the table's entry at ``path`` (``"xpose"``, or ``"xpose", "extract-frames"``) to ``sub``, a
    subparsers object of a parser built elsewhere (tests)."""
    entries: tuple[Entry, ...] = COMMANDS
    for name in path:
        entry = next((e for e in entries if e.name == name), None)
        if entry is None:
            raise KeyError(f"no command {' '.join(path)!r} in the command table")
        entries = entry.commands if isinstance(entry, Group) else ()
    _add(sub, entry)


def entries(group: tuple[Entry, ...] = COMMANDS, prefix: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], Entry]]:
    """(path, entry) for every entry of the table, groups before their commands."""
    out: list[tuple[tuple[str, ...], Entry]] = []
    for entry in group:
        out.append(((*prefix, entry.name), entry))
        if isinstance(entry, Group):
            out += entries(entry.commands, (*prefix, entry.name))
    return out


class LazyParser(argparse.ArgumentParser):
    """A command's parser that adds its arguments (importing its module) the first time it is used."""

    def __init__(self, entry: Entry, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.entry = entry
        self._filled = False

    def fill(self) -> LazyParser:
        """Add the entry's arguments (and, for a group, its commands) now; idempotent."""
        if not self._filled:
            self._filled = True
            if isinstance(self.entry, Group):
                sub = self.add_subparsers(dest=self.entry.dest, required=True, metavar=self.entry.metavar,
                                          parser_class=argparse.ArgumentParser)
                for child in self.entry.commands:
                    _add(sub, child)
            else:
                _function(self.entry.module, self.entry.arguments)(self)
                run = getattr(importlib.import_module(self.entry.module), self.entry.run)
                self.set_defaults(func=_reporting_user_errors(run))
        return self

    def parse_known_args(self, args: Any = None, namespace: Any = None) -> Any:
        return super(LazyParser, self.fill()).parse_known_args(args, namespace)

    def format_usage(self) -> str:
        return super(LazyParser, self.fill()).format_usage()

    def format_help(self) -> str:
        return super(LazyParser, self.fill()).format_help()


# Errors the libraries raise about the user's input (a bad file, too few clips): a command shows
# them as one ``motionpipe: error:`` line, as the engine's own errors, not as a traceback.
USER_ERRORS = (("stages.body.models", "BodyModelError"), ("stages.evaluation.action_protocol", "EvaluationError"),
               ("stages.xpose.frames", "FramesError"))


def _user_error(exc: BaseException) -> bool:
    """Whether ``exc`` is one of :data:`USER_ERRORS` (only modules already imported can have raised one)."""
    import sys

    return any(isinstance(exc, getattr(sys.modules[m], name)) for m, name in USER_ERRORS if m in sys.modules)


def _reporting_user_errors(run: Callable[..., Any]) -> Callable[..., Any]:
    """``run(args)``, with a :data:`USER_ERRORS` exception raised again as the CLI's ``InputError``."""
    import functools

    @functools.wraps(run)
    def call(args: Any) -> Any:
        try:
            return run(args)
        except Exception as exc:
            if not _user_error(exc):
                raise
            raise InputError(str(exc)) from exc

    return call


def _add(sub: Any, entry: Entry) -> None:
    # add_parser records the name and help (what `motionpipe --help` lists); the parser it made is
    # swapped for a LazyParser with the same prog.
    made = sub.add_parser(entry.name, help=entry.help)
    sub.choices[entry.name] = LazyParser(entry, prog=made.prog)


def _function(module: str, name: str) -> Callable[..., Any]:
    """``module.name``, imported when called."""
    def call(*args: Any) -> Any:
        return getattr(importlib.import_module(module), name)(*args)

    call.__qualname__ = f"{module}.{name}"
    return call
