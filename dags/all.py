"""Every DAG at once: the union of the stages of every ``dags/<name>.py`` (but the toy ``demo``),
deduplicated by name, so that one ``motionpipe run --dag all`` plans and runs sources ->
refinement -> features -> shards -> training -> evaluation -> previews in one go, and says
"nothing to do" when all of it is up to date (``make demo``, docs/demo.md).

The member DAGs are found by importing every module of the ``dags`` package when this module is
imported, so stages and DAGs added later are included by themselves. A stage or source name that
two DAGs define differently is an error naming both. Every source is optional here: a workspace
runs what it configures, and the stages of the sources it leaves out have nothing to do.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import pkgutil
from pathlib import Path

import dags
from pipeline import Dag, Source, Stage
from pipeline.errors import DagError

NAME = "all"
EXCLUDED = frozenset({"demo", "all"})  # the toy DAG has its own toy source; this module is the union


def member_dags() -> list[Dag]:
    """The DAG (``dag`` attribute) of every module of the ``dags`` package, by module name."""
    found = []
    for info in sorted(pkgutil.iter_modules(dags.__path__), key=lambda m: m.name):
        if info.name in EXCLUDED or info.name.startswith("_"):
            continue
        value = getattr(importlib.import_module(f"dags.{info.name}"), "dag", None)
        if isinstance(value, Dag):
            found.append(value)
    return found


def union(members: list[Dag], name: str = NAME) -> Dag:
    """One DAG with every member's sources (made optional) and stages, each name once."""
    sources: dict[str, tuple[Source, str]] = {}
    stages: dict[str, tuple[Stage, str]] = {}
    for member in members:
        for src in member.sources.values():
            seen = sources.get(src.name)
            if seen is None:
                sources[src.name] = (dataclasses.replace(src, optional=True), member.name)
            elif (seen[0].pattern, seen[0].clip_id, seen[0].supplementary) != (src.pattern, src.clip_id,
                                                                              src.supplementary):
                raise DagError(f"dag {name!r}: source {src.name!r} differs between dags {seen[1]!r} and "
                               f"{member.name!r} (pattern, clip id or supplementary)")
        for st in member.stages:
            seen_stage = stages.get(st.name)
            if seen_stage is None:
                stages[st.name] = (st, member.name)
            elif seen_stage[0] is not st:
                raise DagError(f"dag {name!r}: stage {st.name!r} is defined differently in dags "
                               f"{seen_stage[1]!r} and {member.name!r}")
    return Dag(name, sources=[s for s, _ in sources.values()], stages=[s for s, _ in stages.values()],
               description="every DAG of dags/ (but the toy demo) in one run: " +
                           ", ".join(m.name for m in members))


dag = union(member_dags())

# -- the embedded default: the synthetic workspace of `motionpipe init DIR --synthetic` -------------
# Demo-sized training and evaluation (docs/demo.md has the time of every step on 2 cores): the
# `tiny` presets, a few steps, small batches, two evaluation seeds. Rules by stage-name prefix, each
# key kept only where the stage's params declare it (stages added later pick their rule up). A
# full-size run sets these tables to the paper presets instead.
DEMO_RULES: tuple[tuple[str, dict[str, object]], ...] = (
    ("t2mgpt_", {"preset": "tiny", "max_steps": 150, "batch_size": 16}),   # ~0.05-0.1 s a step
    ("t2m_evaluator", {"preset": "tiny", "max_steps": 100, "batch_size": 16}),
    ("umcvae_", {"preset": "tiny", "max_steps": 100, "batch_size": 8}),    # ~0.06-0.2 s a step
    ("dsag_", {"preset": "tiny", "max_steps": 60, "batch_size": 8}),       # ~0.35-0.9 s a step
    ("recognizer_", {"max_steps": 100, "batch_size": 16}),
    ("eval_t2mgpt", {"repeats": 2, "batch_size": 8, "diversity_times": 4,   # T2M-GPT: 20 repeats, batches of
                     "mm_texts": 4, "mm_generations": 4, "mm_pairs": 2}),     # 32, 300 pairs, 30 x 10 (the demo's
                                                                              # test split has ~10 clips)
    ("eval_", {"seeds": 2}),                                               # ACTOR: 20
)


def demo_params(graph: Dag) -> dict[str, dict[str, object]]:
    """``[params.<stage>]`` tables of the demo: the first matching :data:`DEMO_RULES` entry of each
    stage that trains (declares ``max_steps``) or evaluates (``seeds`` / ``repeats``)."""
    tables: dict[str, dict[str, object]] = {}
    for st in graph.stages:
        fields = {f.name for f in dataclasses.fields(st.params)} if st.params else set()
        if not fields & {"max_steps", "seeds", "repeats"}:
            continue
        for prefix, table in DEMO_RULES:
            if st.name.startswith(prefix):
                tables[st.name] = {k: v for k, v in table.items() if k in fields}
                break
    return tables


EXAMPLE_PARAMS = demo_params(dag)


def short_params(steps: int = 3) -> dict[str, dict[str, object]]:
    """:data:`EXAMPLE_PARAMS` with ``steps`` training steps and one evaluation seed / repeat: what
    the single-source tests and the release-size rehearsal (bench/bench_scale.py) run, to measure
    the data path rather than training."""
    short = {"max_steps": steps, "seeds": 1, "repeats": 1}
    return {stage: {key: short.get(key, value) for key, value in table.items()}
            for stage, table in EXAMPLE_PARAMS.items()}


DEMO_CLIPS = 16  # per source; from 16 on, the NTU-Xpose train split has the 2+ clips a FID needs


def example_workspace(root: Path, clips: int = DEMO_CLIPS, seed: int = 0) -> dict[str, str]:
    """Every synthetic source (``motionpipe synth`` with ``expose``) under ``root/raw``; returns the
    ``[sources]`` paths. One workspace has one ``[sources.ntu]`` and one ``[sources.humanact12]``
    folder for every DAG, so the Xpose set's Kinect files and HumanAct12 clips are moved into
    ``raw/ntu`` and ``raw/humanact12`` beside the others (a name both sets use is an error)."""
    from dags.sources import example_workspace as sources_example
    from stages.datasets import expose
    from stages.datasets.catalogue import synthesize

    paths = sources_example(root, clips, seed)
    synthesize(root / "raw", [expose.DATASET.name], clips, seed)  # as `motionpipe synth --sources ... expose`
    xpose = root / "raw" / "xpose"
    for sub, into in (("ntu", paths["ntu"]), ("humanact12", paths["humanact12"])):
        _move_files(xpose / sub, root / into)
    paths.update(expose.DATASET.example_paths)
    return paths


def _move_files(src: Path, dst: Path) -> None:
    """Move every file of ``src`` into ``dst`` (then remove ``src``); refuse to overwrite one."""
    names = sorted(p.name for p in src.iterdir())
    clash = [n for n in names if (dst / n).exists()]
    if clash:
        raise DagError(f"synthetic workspace: {src} and {dst} both have {clash[0]} (choose another --clips or seed)")
    for n in names:
        os.replace(src / n, dst / n)
    src.rmdir()
