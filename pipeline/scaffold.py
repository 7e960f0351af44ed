"""``motionpipe init DIR``: a workspace folder with a commented ``pipeline.toml``."""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path

from .config import CONFIG_NAME
from .errors import ConfigError

TEMPLATE = """\
# motionpipe workspace configuration. Relative paths resolve against this file's folder.

[store]
path = ".motionpipe"        # blob store (cas/), manifest.sqlite and the run lock

[executor]
kind = "process"            # "process" (default, one BLAS/torch thread per worker) or "serial"
workers = 0                 # 0 = one per CPU
batch_size = 0              # clips per task; 0 = automatic

[run]
dag = "{dag}"
keep_going = true           # quarantine failing clips and go on

{sources}
# [params.<stage>] tables set the declared parameters of a stage, e.g.
# [params.center]
# root_joint = 0
{params}"""


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise ConfigError(f"example params: cannot write {value!r} to pipeline.toml")


def params_tables(params: dict[str, dict[str, object]]) -> str:
    """``[params.<stage>]`` tables (sorted) for scalar values."""
    return "".join(f"\n[params.{stage}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in sorted(table.items()))
                   for stage, table in sorted(params.items()))


def init_workspace(folder: Path, example: str | None = None, force: bool = False, **options: object) -> Path:
    """Write ``folder/pipeline.toml``. With ``example``, the DAG module ``dags.<example>`` first
    generates its example data under ``folder`` (its ``example_workspace(folder, **options)``
    returns the ``[sources]`` paths; its ``EXAMPLE_PARAMS``, if any, become ``[params.*]``
    tables) and the toml runs that DAG."""
    folder = folder.resolve()
    config = folder / CONFIG_NAME
    if config.exists() and not force:
        raise ConfigError(f"{config} already exists (pass --force to overwrite)")
    folder.mkdir(parents=True, exist_ok=True)
    sources: dict[str, str] = {}
    params: dict[str, dict[str, object]] = {}
    dag = ""
    if example:
        module = importlib.import_module(f"dags.{example}")
        if not hasattr(module, "example_workspace"):
            raise ConfigError(f"DAG {example!r} has no example data to generate")
        accepted = inspect.signature(module.example_workspace).parameters
        unknown = sorted(set(options) - set(accepted))
        if unknown:
            raise ConfigError(f"DAG {example!r}: its example data takes no {', '.join(unknown)} option")
        sources = module.example_workspace(folder, **options)
        params = getattr(module, "EXAMPLE_PARAMS", {})
        dag = example
    lines = [f'[sources.{name}]\npath = "{path}"\n' for name, path in sorted(sources.items())]
    text = TEMPLATE.format(dag=dag, sources="\n".join(lines) or "# [sources.<name>]\n# path = \"raw/<name>\"\n",
                           params=params_tables(params))
    config.write_text(text, encoding="utf-8", newline="\n")
    return config
