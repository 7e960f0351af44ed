"""A workspace that configures only some sources: the stages of the others have nothing to do
(they do not run, are not quarantined, and say why), while an input that is empty for a real
reason is a clear failure naming that reason. The toy ``partial`` DAG: ``raw`` (configured),
``extra`` (an optional dataset) and ``models`` (supplementary files)."""

from __future__ import annotations

import json

EXTRA_STAGES = ("extra_parse", "extra_keep", "extra_total", "extra_report", "extra_offset")
IDLE = "nothing to do (source extra not configured)"


def _partial(ws, extra: str | None = None, extra_files: dict[str, str] | None = None) -> None:
    ws.edit("pipeline.toml", 'dag = "toydags:dag"', 'dag = "toydags:partial_dag"')
    if extra is not None:
        folder = ws.root / extra
        folder.mkdir(exist_ok=True)
        for name, text in (extra_files or {}).items():
            (folder / name).write_text(text)
        ws.set_params(f'[sources.extra]\npath = "{extra}"')


def _quarantine(ws) -> list[dict]:
    return json.loads(ws.cli("quarantine", "list", "--json").stdout)


def test_unconfigured_source_leaves_its_stages_and_consumers_nothing_to_do(toy):
    _partial(toy)
    run = toy.cli("run")  # exit 0 (check=True)
    for name in EXTRA_STAGES:
        assert f"[{name}] {IDLE}" in run.stderr  # once per stage, in the progress log
    assert f"  {IDLE}: {', '.join(EXTRA_STAGES)}" in run.stdout  # once, in the run summary
    assert "run 1: 13 executed\n" in run.stdout  # parse and with_models (6 clips each), model_table
    assert _quarantine(toy) == []

    plan = toy.cli("plan").stdout
    for name in EXTRA_STAGES:
        assert f"{name}: {IDLE}" in plan
    assert "everything is up to date" in plan
    rows = json.loads(toy.cli("plan", "--json").stdout)
    assert sorted(r["stage"] for r in rows if r["state"] == "idle") == sorted(EXTRA_STAGES)

    status = json.loads(toy.cli("status", "--json").stdout)["stages"]
    notes = {s["stage"]: s.get("note") for s in status}
    assert all(notes[name] == IDLE for name in EXTRA_STAGES)
    assert notes["parse"] is None and notes["model_table"] is None
    assert f"extra_total              {IDLE}" in toy.cli("status").stdout
    assert "no-op" in toy.cli("run").stdout


def test_supplementary_source_left_out_is_an_empty_set_its_stages_run_on(toy):
    _partial(toy)
    toy.cli("run")
    outputs = {s["stage"]: s["outputs"] for s in json.loads(toy.cli("status", "--json").stdout)["stages"]}
    assert outputs["model_table"] == 1 and outputs["with_models"] == 6


def test_configured_source_runs_and_unconfiguring_it_drops_its_outputs(toy):
    _partial(toy, "extra", {"e1.txt": "1 2\n", "e2.txt": "3\n"})
    run = toy.cli("run")
    assert IDLE not in run.stdout + run.stderr
    assert "run 1: 25 executed\n" in run.stdout  # 13 + extra_parse 2, extra_keep 2, extra_total 1,
    # extra_report 1, extra_offset 6
    toy.edit("pipeline.toml", '[sources.extra]\npath = "extra"', "")
    run = toy.cli("run")
    assert f"[extra_total] {IDLE}" in run.stderr
    status = {s["stage"]: s for s in json.loads(toy.cli("status", "--json").stdout)["stages"]}
    assert status["extra_offset"]["outputs"] == 0 and status["extra_offset"]["note"] == IDLE
    toy.set_params('[sources.extra]\npath = "extra"')  # back: the earlier results are reused
    run = toy.cli("run")
    assert "executed" not in run.stdout.split("\n")[0] and "cached" in run.stdout
    assert "note" not in {s["stage"]: s for s in json.loads(toy.cli("status", "--json").stdout)["stages"]}["extra_total"]


def test_every_clip_quarantined_is_a_clear_failure_of_the_global_reader(toy):
    _partial(toy, "extra", {"e1.txt": "\n", "e2.txt": " \n"})  # no numbers: extra_parse fails on both
    run = toy.cli("run", check=False)
    assert run.returncode == 1
    failed = {r["stage"]: r for r in _quarantine(toy)}
    assert failed["extra_total"]["error_type"] == "EmptyInput"
    message = failed["extra_total"]["message"]
    assert "input 'parts' from extra_keep is empty" in message
    assert "every clip of stage extra_keep is quarantined or blocked (2; e1: blocked" in message
    assert "KeyError" not in run.stdout
    assert "FAILED extra_total *: EmptyInput: input 'parts' from extra_keep is empty" in run.stdout
    assert "extra_offset" not in failed and "extra_report" not in failed  # blocked by the failed global
    assert "run 1: 13 executed, 3 failed, 9 blocked\n" in run.stdout  # extra_keep 2, extra_report 1, extra_offset 6
    plan = toy.cli("plan").stdout
    assert "  blocked     *: input 'total' from extra_total: quarantined" in plan


def test_a_filter_that_keeps_nothing_names_the_stage(toy):
    _partial(toy, "extra", {"e1.txt": "1\n"})
    toy.set_params("[params.extra_keep]\nabove = 100.0")
    run = toy.cli("run", check=False)
    assert run.returncode == 1
    message = {r["stage"]: r for r in _quarantine(toy)}["extra_total"]["message"]
    assert message == "input 'parts' from extra_keep is empty: stage extra_keep produced no clips from its 1 unit"


def test_configured_source_without_files_is_a_clear_failure(toy):
    _partial(toy, "extra", {})
    run = toy.cli("run", check=False)
    assert run.returncode == 1
    message = {r["stage"]: r for r in _quarantine(toy)}["extra_total"]["message"]
    assert message.startswith("input 'parts' from extra_keep is empty: source extra has no file matching '*.txt' in ")
    assert message.endswith("/extra")
    (toy.root / "extra" / "e1.txt").write_text("4\n")  # fixed: the next run recovers by itself
    assert toy.cli("run").returncode == 0
    assert _quarantine(toy) == []


def test_a_source_no_dag_reads_is_a_config_error(toy):
    _partial(toy)
    (toy.root / "extras").mkdir()
    toy.set_params('[sources.extras]\npath = "extras"')
    run = toy.cli("run", check=False)
    assert run.returncode != 0
    assert "pipeline.toml: sources.extras: no DAG reads a source 'extras'" in run.stderr
