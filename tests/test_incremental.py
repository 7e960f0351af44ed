"""Incrementality: exactly the affected (stage, clip) pairs rerun, nothing else."""

from __future__ import annotations

CLIPS = [f"c{i}" for i in range(6)]
PER_CLIP = ("parse", "scale", "split", "labelled", "positive")


def chain(clip: str) -> set[tuple[str, str]]:
    """Every per-clip action of one source clip (before globals)."""
    return ({(s, clip) for s in PER_CLIP}
            | {("square", f"{clip}/part{i}") for i in range(2)})


def test_second_run_is_a_noop(toy):
    toy.run()
    first = toy.outputs()
    out = toy.run()
    assert toy.executed() == set()
    assert "no-op" in out.stdout
    assert toy.outputs() == first


def test_editing_one_source_clip_reruns_exactly_its_chain(toy):
    toy.run()
    toy.write_clip("c2", "9 9 9 9")
    toy.run()
    ran = toy.executed()
    per_clip = {(s, u) for s, u in ran if s not in ("total", "offset", "bucket")}
    assert per_clip == chain("c2")
    # The global sum changed, so its broadcast consumers all rerun, and every bucket with them.
    assert ("total", "*") in ran
    assert {u for s, u in ran if s == "offset"} == {f"{c}/part{i}" for c in CLIPS for i in range(2)}
    assert {u for s, u in ran if s == "bucket"} == {"b000", "b001", "b002", "b003"}


def test_comment_and_docstring_edits_rerun_nothing(toy):
    toy.run()
    toy.edit("code/toystages/helpers.py", "def scale_values(values, factor):",
             "def scale_values(values, factor):\n    \"\"\"Scale (a new docstring).\"\"\"\n    # a comment")
    toy.append("code/toystages/parse.py", "\n# trailing comment\n\n")
    toy.edit("code/toystages/scale.py", '"""Scale a vector by a factor (uses the helpers module)."""',
             '"""A reworded module docstring."""')
    plan = toy.plan()
    assert [r for r in plan if r["state"] != "fresh"] == []
    toy.run()
    assert toy.executed() == set()


def test_helper_edit_reruns_its_dependents_only(toy):
    toy.run()
    before = toy.outputs()
    toy.edit("code/toystages/helpers.py", "(values * factor)", "(values * factor + 0.0)")
    reasons = {(r["stage"], r["clip"]): r["reason"] for r in toy.plan()}
    assert reasons[("scale", "c0")] == "code of toystages/helpers.py changed"
    assert not any(s == "parse" for s, _ in reasons)
    toy.run()
    ran = toy.executed()
    # Only scale imports helpers; its output bytes are identical (x + 0.0), so nothing downstream reruns.
    assert ran == {("scale", c) for c in CLIPS}
    assert toy.outputs() == before


def test_helper_edit_that_changes_bytes_reruns_downstream(toy):
    toy.run()
    toy.edit("code/toystages/helpers.py", "(values * factor)", "(values * factor + 1.0)")
    toy.run()
    stages = {s for s, _ in toy.executed()}
    assert stages == {"scale", "split", "square", "total", "offset", "bucket"}


def test_param_change_reruns_that_stage_and_downstream_only(toy):
    toy.run()
    toy.set_params("[params.scale]\nfactor = 3.0")
    reasons = {(r["stage"], r["clip"]): r["reason"] for r in toy.plan()}
    assert reasons[("scale", "c1")] == "params.scale.factor changed"
    assert reasons[("split", "c1")] == "input from stage scale changed"
    toy.run()
    stages = {s for s, _ in toy.executed()}
    assert stages == {"scale", "split", "square", "total", "offset", "bucket"}


def test_reverting_a_param_reuses_cached_actions(toy):
    toy.run()
    first = toy.outputs()
    toy.set_params("[params.scale]\nfactor = 3.0")
    toy.run()
    toy.edit("pipeline.toml", "factor = 3.0", "factor = 2.0")
    out = toy.run()
    assert toy.executed() == set()
    assert "cached" in out.stdout
    assert toy.outputs() == first


def test_expand_change_in_one_output_reruns_only_its_downstream(toy):
    toy.run()
    toy.write_clip("c3", "3 4 5 99")  # part0 = [3, 4] unchanged, part1 changes
    toy.run("--stage", "square")
    ran = toy.executed()
    assert ran == {("parse", "c3"), ("scale", "c3"), ("split", "c3"), ("square", "c3/part1")}


def test_expand_new_child_set(toy):
    toy.run()
    toy.write_clip("c4", "1 2 3 4 5 6")  # three parts now
    toy.run("--stage", "square")
    assert {u for s, u in toy.executed() if s == "square"} == {"c4/part0", "c4/part1", "c4/part2"}
    clips = {c for s, c in toy.outputs() if s == "split"}
    assert {"c4/part0", "c4/part1", "c4/part2"} <= clips
    toy.write_clip("c4", "1 2")  # back to one part: the others disappear downstream too
    toy.run()
    outputs = toy.outputs()
    assert ("square", "c4/part1") not in outputs and ("offset", "c4/part2") not in outputs


def test_broadcast_change_reruns_all_consumers(toy):
    toy.run()
    toy.write_clip("c0", "100 0 0 0")
    toy.run()
    offsets = {u for s, u in toy.executed() if s == "offset"}
    assert offsets == {f"{c}/part{i}" for c in CLIPS for i in range(2)}


def test_broadcast_rebuilt_to_identical_bytes_reruns_no_consumer(toy):
    toy.run()
    # Swap two numbers inside c1: its parts change (so total reruns) but the sum is the same.
    toy.write_clip("c1", "2 1 4 3")  # was "1 2 3 4"
    toy.run()
    ran = toy.executed()
    assert ("total", "*") in ran
    offsets = {u for s, u in ran if s == "offset"}
    assert offsets == {"c1/part0", "c1/part1"}  # only the clips whose own input changed


def test_early_cutoff_identical_upstream_bytes_stop_there(toy):
    toy.run()
    toy.write_clip("c5", "5   6\t7 8")  # same numbers, different whitespace
    toy.run()
    assert toy.executed() == {("parse", "c5")}
    reasons = toy.plan()
    assert [r for r in reasons if r["state"] != "fresh"] == []


def test_version_bump_reason(toy):
    toy.run()
    toy.edit("code/toystages/split.py", 'name="square", version="1"', 'name="square", version="2"')
    reasons = {(r["stage"], r["clip"]): r["reason"] for r in toy.plan()}
    assert reasons[("square", "c0/part0")].startswith("version of stage square changed (1 -> 2)")


def test_new_and_removed_clips(toy):
    toy.run()
    toy.write_clip("c9", "1 1 1 1")
    toy.write_meta("c9", "x")
    (toy.root / "raw" / "c0.txt").unlink()
    rows = toy.plan()
    states = {(r["stage"], r["clip"]): (r["state"], r["reason"]) for r in rows}
    assert states[("parse", "c9")] == ("stale", "new clip")
    assert states[("parse", "c0")][0] == "removed"
    toy.run()
    outputs = toy.outputs()
    assert ("parse", "c9") in outputs and ("parse", "c0") not in outputs
    assert ("square", "c0/part0") not in outputs
    assert ("labelled", "c0") not in outputs


def test_output_missing_is_rebuilt(toy):
    toy.run()
    digest = toy.outputs()[("scale", "c2")]
    toy.blob(digest).unlink()
    reasons = {(r["stage"], r["clip"]): r["reason"] for r in toy.plan()}
    assert reasons[("scale", "c2")] == "output missing"
    toy.run()
    assert toy.executed() == {("scale", "c2")}  # same bytes again: nothing downstream reruns
    assert toy.blob(digest).exists()


def test_source_change_reason_and_clip_filter(toy):
    toy.run()
    toy.write_clip("c1", "7 7 7 7")
    toy.write_clip("c2", "8 8 8 8")
    reasons = {(r["stage"], r["clip"]): r["reason"] for r in toy.plan()}
    assert reasons[("parse", "c1")] == "source changed"
    out = toy.run("--clips", "c1")
    ran = toy.executed()
    # Clips derived from c1 (the expand stage's c1/part*) are selected with it; the global
    # stage is skipped, so offset uses the total it has.
    assert ran == chain("c1") | {("offset", "c1/part0"), ("offset", "c1/part1")}
    assert not any(s in ("total", "bucket") for s, _ in ran)
    assert "c2" in {r["clip"] for r in toy.plan() if r["stage"] == "parse"}
    assert out.returncode == 0


def test_source_rescan_reuses_memoised_digests(toy):
    from pipeline.dag import Source
    from pipeline.manifest import Manifest
    from pipeline.scan import scan_source

    toy.run()
    m = Manifest(toy.root / ".motionpipe" / "manifest.sqlite", readonly=True)
    memo = m.source_memo("raw")
    m.close()
    assert len(memo) == 6
    again = scan_source(Source("raw", pattern="*.txt"), toy.root / "raw", memo)
    assert again.hashed == 0 and not again.memo_updates
    import os

    path = toy.root / "raw" / "c1.txt"
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1000))  # touched, same bytes
    touched = scan_source(Source("raw", pattern="*.txt"), toy.root / "raw", memo)
    assert touched.hashed == 1 and touched.files["c1"].digest == memo["c1.txt"][1]


def test_recorded_stage_state_agrees_with_the_unit_by_unit_check(toy):
    """The no-op shortcut (input fingerprint of a clean stage) and the per-unit key check agree."""
    import sys

    toy.run()
    with toy.db() as db:
        recorded = {s for (s,) in db.execute("SELECT stage FROM stage_state")}
    assert recorded == {"parse", "scale", "split", "square", "offset", "labelled", "positive"}

    def plan_details():
        code = ("import json, sys; sys.path.insert(0, 'code');"
                "from pipeline.workspace import Workspace, plan_all;"
                "ws = Workspace.open('.'); plans = plan_all(ws, ws.load_dag());"
                "print(json.dumps([[p.stage.name, sorted(p.fresh_units), sorted(p.fresh_outputs.items()),"
                " sorted(p.fresh_parents.items()), [u.unit for u in p.units]] for p in plans]))")
        import subprocess

        from conftest import REPO
        out = subprocess.run([sys.executable, "-c", code], cwd=toy.root, capture_output=True, text=True,
                             env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
        assert out.returncode == 0, out.stderr
        return out.stdout

    fast = plan_details()
    with toy.db() as db:
        db.execute("DELETE FROM stage_state")
    assert plan_details() == fast
    # A partial run (--clips) changes heads: the shortcut of the stages it touched is dropped.
    toy.write_clip("c1", "5 5 5 5")
    toy.run("--clips", "c1")
    with toy.db() as db:
        after = {s for (s,) in db.execute("SELECT stage FROM stage_state")}
    assert "parse" not in after and "scale" not in after
    rows = {(r["stage"], r["clip"]): r["state"] for r in toy.plan()}
    assert rows[("total", "*")] == "stale" and ("parse", "c1") not in rows
