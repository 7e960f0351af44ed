"""The DSAG h5 export's labels, read the way DSAG's released ``pose.py`` reads them.

``pose.py`` (skelemoa/dsag, models_dsag_umcvae.md §2.1) takes ``y``, subtracts 1, one-hot encodes
it over ``num_class`` columns with numpy fancy indexing (so a label of -1 silently marks the last
class) and names a sample by ``class_name[argmax]``, a 0-based list of the NTU-120 names. The
default export must survive that arithmetic for NTU-Xpose and HumanAct12-Xpose; the 0-based spaces
stay available, and the other label consumers (trainer, recognizer, evaluation, ACTOR layout) keep
naming every class right.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import motionpipe as mp

from pipeline.workspace import Workspace

NTU_TOML = """[run]
dag = "ntu_xpose"
[executor]
kind = "serial"
[sources.ntu]
path = "raw/xpose/ntu"
[sources.expose]
path = "raw/xpose/expose"
"""
HA12_TOML = """[run]
dag = "humanact12_xpose"
[executor]
kind = "serial"
[sources.humanact12]
path = "raw/xpose/humanact12"
[sources.expose_humanact12]
path = "raw/xpose/expose_humanact12"
"""


def released_loader_classes(y: np.ndarray, num_class: int) -> np.ndarray:
    """The class index ``pose.py`` trains a sample as: ``label = y - 1``, a zero (N, num_class)
    array with ``[arange(N), label] = 1``, then argmax."""
    label = np.asarray(y) - 1
    onehot = np.zeros((len(label), num_class))
    onehot[np.arange(len(label)), label] = 1
    return onehot.argmax(axis=1)


def _h5_labels(path: Path) -> list[tuple[str, int]]:
    """(file_name, y) of every sample, train and test."""
    import h5py

    with h5py.File(path) as f:
        return [(name.decode(), int(y)) for prefix in ("", "test_")
                for name, y in zip(f[f"{prefix}file_name"][:], f[f"{prefix}y"][:])]


def _clip_label_name(ws: Path, stage: str, clip: str, space: str) -> str:
    from schemas.clip import ClipRecord

    labels = ClipRecord.from_record(Workspace.open(ws).read_outputs(stage)[clip]).labels
    return next(lab["name"] for lab in labels if lab["space"] == space)


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("raw")
    mp("synth", "--out", str(root), "--sources", "expose", "--clips", "16", "--seed", "3")
    return root


def _workspace(raw: Path, where: Path, toml: str) -> Path:
    shutil.copytree(raw, where / "raw")
    (where / "pipeline.toml").write_text(toml)
    mp("-C", str(where), "run")
    return where


@pytest.fixture(scope="module")
def ntu(raw, tmp_path_factory) -> Path:
    return _workspace(raw, tmp_path_factory.mktemp("ntu"), NTU_TOML)  # every parameter at its default


@pytest.fixture(scope="module")
def ha12(raw, tmp_path_factory) -> Path:
    return _workspace(raw, tmp_path_factory.mktemp("ha12"), HA12_TOML)


def test_default_ntu_h5_gives_pose_py_every_sample_s_true_class(ntu, tmp_path):
    from stages.readers.ntu_naming import CLASS_NAMES

    release_class_name = [CLASS_NAMES[i] for i in range(1, 121)]  # pose.py's 0-based list of the 120 names
    out = tmp_path / "NTU-X.h5"
    done = mp("-C", str(ntu), "export", "dsag-h5", "--out", str(out))
    assert "warning" not in done.stdout
    rows = _h5_labels(out)
    assert len(rows) == len(Workspace.open(ntu).read_outputs("ntu_xpose_dsag")) >= 4
    assert any(name.endswith("A008") for name, _ in rows)  # "sitting down": read as "throw" before
    recovered = released_loader_classes(np.array([y for _, y in rows]), num_class=120)
    for (name, _), index in zip(rows, recovered):
        assert release_class_name[index] == _clip_label_name(ntu, "ntu_clip", name, "ntu120"), name


def test_default_humanact12_h5_gives_dsag_s_loader_every_sample_s_true_class(ha12, tmp_path):
    from stages.readers.humanact12 import ACTOR_CLASS_NAMES, COARSE_SPACE

    out = tmp_path / "HA12-X.h5"
    mp("-C", str(ha12), "export", "dsag-h5", "--dag", "humanact12_xpose", "--out", str(out))
    rows = _h5_labels(out)
    assert len(rows) == len(Workspace.open(ha12).read_outputs("ha12_xpose_dsag")) >= 4
    recovered = released_loader_classes(np.array([y for _, y in rows]), num_class=len(ACTOR_CLASS_NAMES))
    for (name, _), index in zip(rows, recovered):  # the 12 coarse names, 0-based (ACTOR's list)
        assert ACTOR_CLASS_NAMES[index] == _clip_label_name(ha12, "humanact12_clip", name, COARSE_SPACE), name


def test_consumers_of_the_dsag_views_name_every_class_right(ntu, ha12):
    """The trainer's / recognizer's 0-based index and the evaluation's class name agree with the clip."""
    from stages.evaluation.recognizer_training import _class_index, _class_name
    from stages.readers.humanact12 import ACTOR_CLASS_NAMES, COARSE_SPACE
    from stages.readers.ntu_naming import CLASS_NAMES
    from stages.training.dsag import leg_class_indices

    for ws, view, stage, space, names in ((ntu, "dsag", "ntu_clip", "ntu120", [CLASS_NAMES[i] for i in range(1, 121)]),
                                          (ha12, "dsag_ha12", "humanact12_clip", COARSE_SPACE, ACTOR_CLASS_NAMES)):
        samples = Workspace.open(ws).read_outputs(f"{view}_samples")
        assert samples
        for child in samples:
            meta = samples[child]["meta"]
            truth = _clip_label_name(ws, stage, meta["clip_id"], space)
            assert names[_class_index(meta)] == _class_name(meta) == truth, child
    first = Workspace.open(ntu).read_outputs("dsag_samples")
    space = first[sorted(first)[0]]["meta"]["label_space"]
    assert space["num_classes"] == 120 and space["first_id"] == 1
    assert leg_class_indices(space) == (23, 25, 98, 99, 101)  # NTU 24, 26, 99, 100, 102, 0-based


def test_actor_layout_keeps_actor_s_0_based_y(ha12):
    w = Workspace.open(ha12)
    dsag, actor = w.read_outputs("ha12_xpose_dsag"), w.read_outputs("ha12_xpose_actor")
    for clip in dsag:
        assert actor[clip]["meta"]["y"] == dsag[clip]["meta"]["label"] - 1
        assert actor[clip]["meta"]["label_space"]["space"] == "coarse0"


def test_a_0_based_label_space_is_an_option_and_the_export_warns(raw, tmp_path):
    ws = _workspace(raw, tmp_path / "pos0", NTU_TOML + '[params.ntu_xpose_sequence]\nlabel_space = "position0"\n')
    out = tmp_path / "pos0.h5"
    done = mp("-C", str(ws), "export", "dsag-h5", "--out", str(out))
    assert "warning: y is 0-based (label space 'position0')" in done.stdout and "label_space = 'ntu1'" in done.stdout
    import h5py

    from stages.xpose.selection import RELEASED_94

    with h5py.File(out) as f:
        assert json.loads(f.attrs["label_space"])["space"] == "position0"
    rows = _h5_labels(out)
    for name, y in rows:
        assert RELEASED_94[y] == int(name[-3:])  # the index in the released 94-class list
    misread = released_loader_classes(np.array([y for _, y in rows]), num_class=120) + 1
    assert all(a != int(name[-3:]) for a, (name, _) in zip(misread, rows))  # what pose.py would do with it


def test_label_space_helpers():
    from stages.training.dsag import class_index
    from stages.xpose import selection

    assert [selection.first_class_id(s) for s in ("ntu1", "coarse1", "fine1", "position0", "ntu0", "coarse0")] == [
        1, 1, 1, 0, 0, 0]
    assert class_index(8, {"space": "ntu1"}) == 7 and class_index(7, {"space": "ntu0"}) == 7
    assert class_index(12, {"dataset": "humanact12", "space": "coarse1"}) == 11
    labels = [{"space": "humanact12_coarse", "id": 6, "name": "sit"},
              {"space": "humanact12_fine", "id": 20, "name": "sit"}]
    spaces = ("coarse1", "coarse0", "fine1", "fine0")
    assert [selection.humanact12_label(labels, s, "c") for s in spaces] == [7, 6, 21, 20]
    with pytest.raises(ValueError, match="unknown HumanAct12 label space 'coarse2'"):
        selection.humanact12_label(labels, "coarse2", "c")
    assert selection.clip_label_space(selection.humanact12_label_space_record("fine1")) == "humanact12_fine"
    assert selection.clip_label_space(selection.label_space_record("released94", "ntu1")) is None


def test_sample_dsag_takes_the_label_space_id_and_samples_that_class(ntu, tmp_path):
    """``sample dsag --action 8`` (NTU A008 in ``ntu1``) draws the model's class index 7, whether the
    label space comes from the checkpoint or, for a stage's record, from the view's samples."""
    import argparse

    from stages.cli.action_sample import _dsag_label_space
    from stages.training.checkpoint import save_checkpoint
    from stages.training.dsag import load_dsag_checkpoint, sample_dsag

    mp("-C", str(ntu), "export", "shards", "--view", "dsag", "--out", str(tmp_path / "dsag"))
    run = tmp_path / "run"
    mp("train", "dsag", "--shards", str(tmp_path / "dsag"), "--out", str(run), "--max-steps", "2", "--batch-size", "2",
       "--no-progress")
    out = tmp_path / "a008.npy"
    mp("sample", "dsag", "--checkpoint", str(run / "last.pt"), "--action", "8", "--seed", "4", "-o", str(out))
    direct = sample_dsag(run / "last.pt", 7, seed=4, num=1)
    n = int(np.asarray(direct["length"]).reshape(-1)[0])
    np.testing.assert_array_equal(np.load(out), direct["joints"][0][:n])
    ckpt = load_dsag_checkpoint(run / "last.pt")
    assert json.loads(ckpt["label_space"])["space"] == "ntu1"
    bare = save_checkpoint(tmp_path / "bare.pt", {k: v for k, v in ckpt.items() if k != "label_space"})
    args = argparse.Namespace(checkpoint=None, stage=None, workspace=str(ntu))
    assert _dsag_label_space(args, bare)["space"] == "ntu1"  # a stage record: the dsag view's samples
