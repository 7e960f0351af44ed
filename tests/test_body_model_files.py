"""Body-model files are untrusted input: crafted .pkl/.npz files are refused without running
anything, and the official chumpy pickle layout still loads (without chumpy)."""

from __future__ import annotations

import os
import pickle
import sys

import numpy as np
import pytest
from synthetic_body_model import (
    FakeCh,
    FakeChAdd,
    FakeOldCsc,
    official_pickle_bytes,
    synthetic_model_arrays,
    write_official_pickle,
    write_synthetic_model,
)

from stages.body.models import (
    BodyModelConfig,
    BodyModelError,
    joints_from_pose,
    load_body_model,
    rest_joints,
)
from stages.readers.safe_pickle import StandIn, UnsafePickleError, loads_pickle

N_BODY = {"smpl": 23, "smplh": 21, "smplx": 21}


class ExecPayload:
    """Unpickles as ``exec(...)`` creating ``marker``: proof that a file's code ran."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return exec, (f"open({self.marker!r}, 'w').close()",)


def plain_pickle_arrays(model_type="smpl", seed=0) -> dict:
    data = synthetic_model_arrays(model_type, seed=seed)
    data["bs_style"] = "lbs"
    return data


def random_pose(model_type, frames=5, seed=4):
    rng = np.random.default_rng(seed)
    args = (rng.normal(scale=0.5, size=(frames, 3)), rng.normal(scale=0.5, size=(frames, 3 * N_BODY[model_type])),
            rng.normal(size=10), rng.normal(size=(frames, 3)))
    extra = {}
    if model_type != "smpl":
        extra = dict(left_hand_pose=rng.normal(scale=0.3, size=(frames, 45)),
                     right_hand_pose=rng.normal(scale=0.3, size=(frames, 45)))
    return args, extra


def joints_of(path, model_type, **config):
    model = load_body_model(BodyModelConfig(model_type, path, dtype="float64", **config))
    args, extra = random_pose(model_type)
    return joints_from_pose(model, *args, **extra), rest_joints(model)


# -- controls: the payloads are live --------------------------------------------------------------


def test_payloads_run_under_plain_pickle_and_allow_pickle(tmp_path):
    """Control: the crafted files below DO run code when opened the way the old loader did."""
    marker = tmp_path / "control_pkl"
    pickle.loads(pickle.dumps({"v_template": ExecPayload(marker)}, protocol=2))
    assert marker.exists()
    marker = tmp_path / "control_npz"
    np.savez(tmp_path / "m.npz", shapedirs=np.array([ExecPayload(marker)], dtype=object))
    with np.load(tmp_path / "m.npz", allow_pickle=True) as npz:
        npz["shapedirs"]
    assert marker.exists()


# -- malicious files ------------------------------------------------------------------------------


@pytest.mark.parametrize("where", ["v_template", "unused_key", "inside_chumpy_state"])
@pytest.mark.parametrize("protocol", [0, 2, 4])
@pytest.mark.parametrize("model_type", ["smpl", "smplh", "smplx"])
def test_malicious_pkl_model_is_refused_and_does_not_run(tmp_path, model_type, protocol, where):
    marker = tmp_path / "PWNED"
    data = plain_pickle_arrays(model_type)
    if where == "v_template":
        data["v_template"] = ExecPayload(marker)
    elif where == "unused_key":
        data["pose_training_info"] = {"note": ExecPayload(marker)}
    else:  # a chumpy array whose state carries the payload
        data["v_template"] = FakeCh(np.zeros((3, 3)))
        data["v_template"].x = ExecPayload(marker)
    prefix = {"smpl": "SMPL", "smplh": "SMPLH", "smplx": "SMPLX"}[model_type]
    path = tmp_path / f"{prefix}_NEUTRAL.pkl"
    path.write_bytes(official_pickle_bytes(data, protocol))
    with pytest.raises(BodyModelError) as info:
        load_body_model(BodyModelConfig(model_type, path))
    message = str(info.value)
    assert not marker.exists(), "the model file's payload ran"
    assert str(path) in message
    assert "exec'" in message and "refused" in message and "nothing in it was run" in message


@pytest.mark.parametrize("key", ["shapedirs", "J_regressor", "f"])
@pytest.mark.parametrize("model_type", ["smpl", "smplh", "smplx"])
def test_malicious_npz_model_is_refused_naming_file_and_key(tmp_path, model_type, key):
    synth = write_synthetic_model(tmp_path, model_type, fmt="npz")
    marker = tmp_path / "PWNED"
    arrays = dict(np.load(synth.path))
    arrays[key] = np.array([ExecPayload(marker)], dtype=object)
    np.savez(synth.path, **arrays)
    with pytest.raises(BodyModelError) as info:
        load_body_model(BodyModelConfig(model_type, synth.path))
    assert not marker.exists(), "the model file's payload ran"
    assert str(synth.path) in str(info.value)
    assert f"model key {key!r} is a pickled object array; refused" in str(info.value)


def test_object_arrays_in_keys_smplx_does_not_use_are_never_read(tmp_path):
    """The official SMPL-X .npz pickles dicts in joint2num/part2num: those keys are skipped unread."""
    synth = write_synthetic_model(tmp_path / "a", "smplx")
    marker = tmp_path / "PWNED"
    arrays = dict(np.load(synth.path))
    arrays["joint2num"] = np.array({"pelvis": 0, "payload": ExecPayload(marker)}, dtype=object)
    arrays["part2num"] = np.array({"global": 0}, dtype=object)
    with_dicts = tmp_path / "b" / synth.path.name
    with_dicts.parent.mkdir()
    np.savez(with_dicts, **arrays)
    got, rest = joints_of(with_dicts, "smplx")
    assert not marker.exists(), "an unused key was unpickled"
    want, want_rest = joints_of(synth.path, "smplx")
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(rest, want_rest)


# -- the official chumpy layout -------------------------------------------------------------------


@pytest.fixture
def no_chumpy(monkeypatch):
    """Any ``import chumpy`` fails while the test runs (it is not installed, and must not be needed)."""
    for name in ("chumpy", "chumpy.ch", "chumpy.reordering", "chumpy.ch_ops"):
        monkeypatch.setitem(sys.modules, name, None)


@pytest.mark.parametrize("reorderings", [False, True], ids=["ch", "ch-select-transpose"])
@pytest.mark.parametrize("model_type", ["smpl", "smplh"])
def test_official_chumpy_pickle_gives_the_npz_joints(tmp_path, model_type, reorderings, no_chumpy):
    official = write_official_pickle(tmp_path / "pkl", model_type, reorderings=reorderings, seed=3)
    assert b"chumpy.ch" in official.path.read_bytes() and b"scipy.sparse.csc" in official.path.read_bytes()
    plain = write_synthetic_model(tmp_path / "npz", model_type, fmt="npz", seed=3)
    got, got_rest = joints_of(official.path, model_type)
    want, want_rest = joints_of(plain.path, model_type)
    assert np.abs(want - want[:, :1]).max() > 0.05  # a real skeleton, not zeros
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_rest, want_rest)
    expected_rest = official.arrays["J_regressor"] @ official.arrays["v_template"]
    np.testing.assert_allclose(got_rest, expected_rest, atol=1e-6)


def test_computed_chumpy_expression_is_an_error_only_where_smplx_needs_it(tmp_path, no_chumpy):
    arrays = synthetic_model_arrays("smpl")
    ignored = write_official_pickle(tmp_path / "a", "smpl",
                                    extra={"J": FakeChAdd(FakeCh(arrays["J"]), FakeCh(np.zeros((24, 3))))})
    load_body_model(BodyModelConfig("smpl", ignored.path))  # 'J' is not used: ignored
    needed = write_official_pickle(tmp_path / "b", "smpl",
                                   extra={"weights": FakeChAdd(FakeCh(arrays["weights"]), FakeCh(0.0))})
    with pytest.raises(BodyModelError) as info:
        load_body_model(BodyModelConfig("smpl", needed.path))
    message = str(info.value)
    assert str(needed.path) in message and "model key 'weights'" in message
    assert "chumpy.ch_ops.add" in message and "clean_ch.py" in message


def test_a_corrupt_sparse_regressor_names_the_key(tmp_path):
    csc = FakeOldCsc(synthetic_model_arrays("smpl")["J_regressor"])
    csc.state["indices"] = csc.state["indices"] + 1000
    bad = write_official_pickle(tmp_path, "smpl", extra={"J_regressor": csc})
    with pytest.raises(BodyModelError, match=r"SMPL_NEUTRAL\.pkl: model key 'J_regressor'.*out of range"):
        load_body_model(BodyModelConfig("smpl", bad.path))


def test_a_pickle_of_a_chumpy_object_alone_is_not_a_model(tmp_path):
    path = tmp_path / "SMPL_NEUTRAL.pkl"
    path.write_bytes(official_pickle_bytes(FakeCh(np.zeros(3))))
    with pytest.raises(BodyModelError, match=r"SMPL_NEUTRAL\.pkl: expected a pickled dict.*got chumpy\.ch\.Ch"):
        load_body_model(BodyModelConfig("smpl", path))


# -- smplx itself never opens the user's file -----------------------------------------------------


@pytest.mark.parametrize("model_type,fmt", [("smpl", "pkl"), ("smpl", "npz"), ("smplh", "pkl"), ("smplh", "npz"),
                                            ("smplx", "npz"), ("smplx", "pkl")])
def test_smplx_is_given_arrays_not_the_model_file(tmp_path, monkeypatch, model_type, fmt):
    import smplx.body_models as smplx_body_models

    synth = write_synthetic_model(tmp_path / "models", model_type, fmt=fmt)
    opened = []
    real_load = np.load

    def spy_load(file, *args, **kwargs):
        opened.append((str(file), kwargs.get("allow_pickle", False)))
        return real_load(file, *args, **kwargs)

    def no_pickle(*args, **kwargs):
        raise AssertionError("smplx unpickled something")

    monkeypatch.setattr(np, "load", spy_load)
    monkeypatch.setattr(smplx_body_models.pickle, "load", no_pickle)
    model = load_body_model(BodyModelConfig(model_type, synth.path))
    assert model.path == synth.path
    assert all(not allow for path, allow in opened if path == str(synth.path)), opened
    if model_type == "smplx":  # its private copy: only plain arrays, in a temporary folder since removed
        copies = [path for path, _ in opened if path != str(synth.path)]
        assert len(copies) == 1 and str(tmp_path) not in copies[0]
        assert not os.path.exists(copies[0])
    else:
        assert all(path == str(synth.path) for path, _ in opened), opened


# -- the restricted unpickler's stand-ins ---------------------------------------------------------


@pytest.mark.parametrize("protocol", range(0, pickle.HIGHEST_PROTOCOL + 1))
def test_stand_ins_record_state_and_are_off_by_default(protocol):
    data = official_pickle_bytes({"a": FakeCh(np.arange(3.0))}, protocol)
    with pytest.raises(UnsafePickleError, match=r"chumpy\.ch\.Ch|copy_?reg\._reconstructor"):
        loads_pickle(data, "m.pkl")
    out = loads_pickle(data, "m.pkl", stand_ins={"chumpy.*"})
    ch = out["a"]
    assert isinstance(ch, StandIn) and ch.global_name == "chumpy.ch.Ch"
    assert np.array_equal(ch.state["x"], np.arange(3.0)) and ch.state["_dirty_vars"] == {"x"}
    exact = loads_pickle(data, "m.pkl", stand_ins={"chumpy.ch.Ch"})
    assert isinstance(exact["a"], StandIn) and exact["a"].global_name == "chumpy.ch.Ch"
    with pytest.raises(UnsafePickleError, match=r"chumpy\.ch\.Ch"):
        loads_pickle(data, "m.pkl", stand_ins={"chumpy.reordering.*"})


def test_stand_ins_take_no_constructor_arguments_and_reconstruct_nothing_else():
    # REDUCE: chumpy.ch.Ch("x") -- a stand-in is never called with arguments
    called = b"\x80\x02cchumpy.ch\nCh\nX\x01\x00\x00\x00x\x85R."
    with pytest.raises(Exception, match="no constructor arguments"):
        loads_pickle(called, "m.pkl", stand_ins={"chumpy.*"})
    # copy_reg._reconstructor(collections.OrderedDict, object, None): only stand-in classes
    other = b"ccopy_reg\n_reconstructor\n(ccollections\nOrderedDict\nc__builtin__\nobject\nNtR."
    with pytest.raises(Exception, match="only allowed for stand-in classes"):
        loads_pickle(other, "m.pkl", stand_ins={"chumpy.*"})
    with pytest.raises(UnsafePickleError, match=r"os\.system"):
        loads_pickle(b"cos\nsystem\n.", "m.pkl", stand_ins={"chumpy.*"})
