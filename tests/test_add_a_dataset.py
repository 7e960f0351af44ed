"""Adding a dataset touches one module and one DAG line (docs/datasets.md, "Adding a dataset").

A copy of the project's code gets ``stages/datasets/mocap.py`` (tests/toydataset/mocap.py) and one
more entry in ``dags/sources.py``'s dataset list; nothing else changes. Then ``synth``,
``convert``, ``inspect`` and a run of the ``sources`` DAG all know the new dataset."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
TOY = Path(__file__).parent / "toydataset" / "mocap.py"
DAG_LINE = "DATASETS = [ntu.DATASET,"


def _copy_project(dest: Path) -> Path:
    for package in ("pipeline", "stages", "schemas", "dags"):
        shutil.copytree(REPO / package, dest / package, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(REPO / "docs", dest / "docs")
    return dest


def _changed_files(a: Path, b: Path) -> list[str]:
    names = {p.relative_to(root).as_posix() for root in (a, b) for p in root.rglob("*.py")}
    return sorted(n for n in names if not (a / n).exists() or not (b / n).exists()
                  or (a / n).read_bytes() != (b / n).read_bytes())


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Path:
    root = _copy_project(tmp_path_factory.mktemp("with_mocap") / "code")
    shutil.copy(TOY, root / "stages" / "datasets" / "mocap.py")
    dag = root / "dags" / "sources.py"
    text = dag.read_text()
    assert text.count(DAG_LINE) == 1
    text = text.replace("from stages.datasets import amass,",
                        "from stages.datasets import mocap\nfrom stages.datasets import amass,")
    text = text.replace(DAG_LINE, "DATASETS = [mocap.DATASET, ntu.DATASET,")
    dag.write_text(text)
    return root


def mp(project: Path, *args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(project)}
    done = subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, env=env,
                          cwd=cwd or project, timeout=300)
    assert done.returncode == 0, f"motionpipe {' '.join(args)}: {done.returncode}\n{done.stdout}\n{done.stderr}"
    return done


def test_the_change_is_one_module_and_one_dag_line(project, tmp_path):
    original = _copy_project(tmp_path / "original")
    assert _changed_files(original, project) == ["dags/sources.py", "stages/datasets/mocap.py"]
    old = (original / "dags/sources.py").read_text().splitlines()
    new = (project / "dags/sources.py").read_text().splitlines()
    assert len(new) - len(old) == 1  # the import line; the dataset list line is edited in place
    assert sum(a != b for a, b in zip(old, [n for n in new if n != "from stages.datasets import mocap"])) == 1


def test_synth_convert_inspect_and_a_run_know_the_new_dataset(project, tmp_path):
    raw = tmp_path / "raw"
    out = mp(project, "synth", "--out", str(raw), "--sources", "mocap", "--clips", "3", "--seed", "1").stdout
    assert "mocap: folder=" in out and sorted(p.name for p in (raw / "mocap").iterdir()) == \
        ["clip000.mocap", "clip001.mocap", "clip002.mocap"]
    mp(project, "convert", str(raw / "mocap" / "clip001.mocap"), "-o", str(tmp_path / "c.npz"),
       "--source", "mocap")
    info = json.loads(mp(project, "inspect", str(raw / "mocap" / "clip002.mocap"), "--json").stdout)  # guessed
    assert (info["source"], info["frames"], info["joints"], info["skeleton"]) == ("mocap", 7, 22, "t2m22")

    ws = tmp_path / "ws"
    ws.mkdir()
    (ws / "pipeline.toml").write_text(f'[run]\ndag = "sources"\n[sources.mocap]\npath = "{raw / "mocap"}"\n')
    run = mp(project, "-C", str(ws), "run", "--stage", "mocap_clip")
    assert "[mocap_clip] done: 3 executed" in run.stdout + run.stderr
    with np.load(tmp_path / "c.npz") as z:
        assert z["joints"].shape == (1, 6, 22, 3)
