"""The dataset catalogue (stages/datasets): one module per dataset, DAGs that list datasets, the
``convert`` readers, and synthetic seeds that never move."""

import ast
from pathlib import Path

import pytest

from stages.datasets import Dataset
from stages.datasets.catalogue import guess_reader, readers, registry, sources_of, synth_order

REPO = Path(__file__).resolve().parents[1]


def test_every_dataset_module_declares_one_dataset_and_names_are_unique():
    found = registry()
    assert sorted(found) == ["amass", "babel", "body_models", "expose", "h36m", "humanact12", "humanml3d", "ntu",
                             "uestc"]
    assert all(isinstance(ds, Dataset) and ds.sources for ds in found.values())


def test_each_dataset_points_to_a_docs_section_that_exists():
    for ds in registry().values():
        file, heading = ds.docs
        headings = [line.lstrip("#").strip() for line in (REPO / file).read_text().splitlines() if line.startswith("#")]
        assert any(h.startswith(heading) for h in headings), (ds.name, file, heading)


def test_the_seed_slots_are_fixed_so_synthetic_bytes_never_move():
    # seed * 1000 + slot: these numbers are part of every `motionpipe synth` set; never renumber them.
    assert {ds.name: ds.synth.seed_slot for ds in synth_order()} == {
        "humanact12": 0, "uestc": 1, "ntu": 2, "amass": 3, "babel": 4, "humanml3d": 5, "h36m": 6, "expose": 7}


@pytest.mark.parametrize("name, reader", [
    ("S001C001P001R001A001.skeleton", "ntu"), ("humanact12poses.pkl", "humanact12-pkl"),
    ("vibe_cache_refined.pkl", "uestc"), ("P01G01R01F0001T0064A0101.npy", "humanact12"),
    ("S1/walking_1.txt", "h36m-expmap"), ("S1/MyPoseFeatures/D3_Positions/Walking.cdf", "h36m-d3"),
    ("Walking.cdf.mat", "h36m-d3"), ("data_3d_h36m.npz", "videopose3d"), ("CMU/01/01_01_poses.npz", "amass"),
    ("notes.md", None),
])
def test_a_file_name_points_to_its_reader_and_the_catch_all_comes_last(name, reader):
    assert guess_reader(Path("/nowhere") / name) == reader


def test_readers_are_the_convert_sources():
    assert sorted(readers()) == ["amass", "h36m-d3", "h36m-expmap", "humanact12", "humanact12-pkl", "ntu", "uestc",
                                 "videopose3d"]


def test_dags_list_datasets_not_patterns():
    """No DAG module declares a Source itself (but the toy demo DAG), and every source of every DAG
    is one a dataset declares, the same object."""
    from pipeline.dag import known_dags

    for path in sorted((REPO / "dags").glob("*.py")):
        calls = [n for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.Call)
                 and getattr(n.func, "id", getattr(n.func, "attr", None)) == "Source"]
        assert not calls or path.name == "demo.py", path
    declared = {s.name: s for s in sources_of(registry().values())}
    for dag in known_dags("all"):
        if dag.name == "demo":
            continue
        for name, src in dag.sources.items():
            assert name in declared, (dag.name, name)
            assert (src.pattern, src.clip_id, src.supplementary) == \
                (declared[name].pattern, declared[name].clip_id, declared[name].supplementary), (dag.name, name)


def test_a_synth_writer_is_named_not_imported_so_its_code_stays_out_of_the_stage_digests():
    from pipeline.keys import stage_code_digest

    for ds in registry().values():
        for st in ds.stages:
            assert not any(f.startswith("stages/synth/") for f in stage_code_digest(st).files), (ds.name, st.name)


def test_a_duplicate_source_name_across_datasets_is_refused():
    from pipeline import Source
    from stages.datasets.catalogue import _check_unique

    a = Dataset(name="a", title="A", sources=(Source("x", pattern="*.a"),))
    b = Dataset(name="b", title="B", sources=(Source("x", pattern="*.b"),))
    with pytest.raises(ValueError, match="datasets 'a' and 'b' both declare source 'x'"):
        _check_unique([a, b])


def test_the_old_synth_name_xpose_still_works_for_one_release_and_says_so(capsys):
    from stages.cli.datasets import _synth_sources

    assert _synth_sources(["ntu", "xpose"]) == ["ntu", "expose"]
    assert "synth --sources xpose is now expose" in capsys.readouterr().err
    assert _synth_sources(["xpose"], release=True) == ["xpose"]  # never a release writer: refused as before
