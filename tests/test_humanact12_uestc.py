"""HumanAct12 (raw folder, ACTOR pickle) and UESTC (ACTOR layout): synth -> read round trips,
name parsing, the restricted unpickler and its refusals, splits and dropped views.

Real name lists from ../shared/samples (HumanML3D index.csv, surreact's 25,600 UESTC names) are
used when present; those tests skip otherwise.
"""

from __future__ import annotations

import collections
import math
import os
import pickle
import re
from pathlib import Path

import numpy as np
import pytest

from pipeline.digest import file_sha256
from stages.readers import humanact12 as ha
from stages.readers import safe_pickle, uestc
from stages.readers.errors import ReaderError
from stages.readers.safe_pickle import (
    UnsafePickleError,
    load_array,
    load_pickle,
    loads_pickle,
)
from stages.synth import humanact12_writer as haw
from stages.synth import uestc_writer as uw

SAMPLES = Path(__file__).resolve().parent.parent.parent / "shared" / "samples"
HUMANML3D_INDEX = SAMPLES / "humanact12" / "humanml3d_index.csv"
UESTC_NAMES = SAMPLES / "uestc" / "surreact_25600seq_all.txt"
READER_FILES = [Path(ha.__file__), Path(uestc.__file__), Path(safe_pickle.__file__)]


# -- payloads -----------------------------------------------------------------------------------------
class SystemPayload:
    """Unpickling calls os.system("touch <marker>")."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


class EvalPayload:
    """Unpickling calls builtins.eval(...) that creates <marker>."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return eval, (f"open({str(self.marker)!r}, 'w').close()",)


class ExecPayload:
    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return exec, (f"open({str(self.marker)!r}, 'w').close()",)


PAYLOADS = {"os.system": (SystemPayload, f"{os.system.__module__}.system"),
            "builtins.eval": (EvalPayload, "builtins.eval"),
            "builtins.exec": (ExecPayload, "builtins.exec")}


def _payload_pickle(kind: str, marker: Path, wrap: str = "bare", protocol: int = 4) -> bytes:
    cls, _ = PAYLOADS[kind]
    payload = cls(marker)
    if wrap == "bare":
        obj = payload
    elif wrap == "nested":  # refused mid-stream, after harmless arrays were rebuilt
        obj = {"poses": [np.zeros((3, 72))], "joints3D": [np.zeros((3, 24, 3))], "y": [0, payload]}
    elif wrap == "object_array":
        obj = {"x": np.array([1.5, payload], dtype=object)}
    else:
        raise AssertionError(wrap)
    return pickle.dumps(obj, protocol=protocol)


# -- safe_pickle --------------------------------------------------------------------------------------
@pytest.mark.parametrize("protocol", range(0, pickle.HIGHEST_PROTOCOL + 1))
def test_restricted_unpickler_rebuilds_arrays_and_builtins(protocol):
    value = {"f32": np.arange(12, dtype=np.float32).reshape(3, 4), "f64_fortran": np.asfortranarray(np.ones((2, 3))),
             "int": np.arange(5), "strided": np.arange(20.0)[::3], "str_arr": np.array(["ab", "c"]),
             "rec": np.zeros(2, dtype=[("a", "<f4"), ("b", "<i2")]), "obj": np.array([1, "a", None], dtype=object),
             "scalar": np.float64(2.5), "iscalar": np.int32(-3), "bool": np.bool_(True), "dtype": np.dtype("<f4"),
             "list": [1, 2.5, "x", None, True], "tuple": (1, (2, 3)), "set": {1, 2}, "frozen": frozenset({3}),
             "bytes": b"\x00\xff", "bytearray": bytearray(b"ab"), "complex": 1 + 2j,
             "ordered": collections.OrderedDict(a=1), "empty": []}
    out = loads_pickle(pickle.dumps(value, protocol=protocol))
    assert out.keys() == value.keys()
    for key, want in value.items():
        got = out[key]
        assert type(got) is type(want), key
        if isinstance(want, np.ndarray):
            assert got.dtype == want.dtype and got.shape == want.shape and (got == want).all(), key
        else:
            assert got == want, key


def test_numpy1_module_names_are_accepted():
    """Pickles written by numpy 1.x name numpy.core.multiarray; they map to numpy._core."""
    data = pickle.dumps({"a": np.arange(6.0).reshape(2, 3), "s": np.float32(1.5)}, protocol=2)
    old = data.replace(b"numpy._core.multiarray", b"numpy.core.multiarray")
    assert b"numpy.core.multiarray" in old
    out = loads_pickle(old)
    assert (out["a"] == np.arange(6.0).reshape(2, 3)).all() and out["s"] == np.float32(1.5)


def test_payloads_are_live_with_plain_pickle(tmp_path):
    """Control: the same bytes DO run their payload under pickle.loads (so the refusals below mean something)."""
    for kind in PAYLOADS:
        marker = tmp_path / f"control_{kind}"
        pickle.loads(_payload_pickle(kind, marker))
        assert marker.exists(), kind


@pytest.mark.parametrize("wrap", ["bare", "nested", "object_array"])
@pytest.mark.parametrize("kind", sorted(PAYLOADS))
@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_malicious_pickle_is_refused_and_does_not_run(tmp_path, kind, wrap, protocol):
    marker = tmp_path / "PWNED"
    path = tmp_path / "evil.pkl"
    path.write_bytes(_payload_pickle(kind, marker, wrap, protocol))
    with pytest.raises(UnsafePickleError) as err:
        load_pickle(path)
    assert not marker.exists(), "the payload ran"
    refused = PAYLOADS[kind][1]
    if protocol < 3:  # protocol 2 spells builtins the Python 2 way; the error quotes the stream
        refused = refused.replace("builtins.", "__builtin__.")
    assert err.value.global_name == refused
    assert str(path) in str(err.value) and repr(refused) in str(err.value)
    assert isinstance(err.value, ReaderError) and isinstance(err.value, pickle.UnpicklingError)


@pytest.mark.parametrize("module,name", [("os", "system"), ("posix", "system"), ("subprocess", "Popen"),
                                         ("builtins", "getattr"), ("builtins", "__import__"), ("__builtin__", "eval"),
                                         ("numpy", "load"), ("numpy.lib.npyio", "load"), ("copyreg", "_reconstructor"),
                                         ("functools", "partial"), ("numpy.testing", "assert_"), ("torch", "load")])
def test_any_other_global_is_refused_by_name(module, name):
    data = f"c{module}\n{name}\n.".encode()  # protocol-0 GLOBAL opcode, then STOP
    with pytest.raises(UnsafePickleError, match=re.escape(f"{module}.{name}")):
        loads_pickle(data, "x.pkl")


def test_codecs_encode_only_does_latin1():
    ok = pickle.dumps(b"\x00\x01\xfe", protocol=2)
    assert b"_codecs" in ok and loads_pickle(ok) == b"\x00\x01\xfe"
    evil = b"c_codecs\nencode\n(Vabc\nVrot13\ntR."
    with pytest.raises(ReaderError, match="latin1"):
        loads_pickle(evil, "evil.pkl")


def test_persistent_ids_and_garbage_give_clear_errors(tmp_path):
    with pytest.raises(UnsafePickleError, match="persistent id"):
        loads_pickle(b"Pabc\n.", "p.pkl")
    bad = tmp_path / "truncated.pkl"
    bad.write_bytes(pickle.dumps({"a": np.zeros(10)})[:-7])
    with pytest.raises(ReaderError, match=re.escape(str(bad))):
        load_pickle(bad)
    with pytest.raises(ReaderError, match="cannot open pickle"):
        load_pickle(tmp_path / "missing.pkl")


def test_npy_and_npz_are_never_unpickled(tmp_path, monkeypatch):
    marker = tmp_path / "PWNED"
    evil = np.array([1.0, SystemPayload(marker)], dtype=object)
    np.save(tmp_path / "evil.npy", evil, allow_pickle=True)
    np.savez(tmp_path / "evil.npz", ok=np.zeros(3), bad=evil)
    calls = []
    real_load = np.load

    def spy(*args, **kwargs):
        calls.append(kwargs.get("allow_pickle", "default"))
        return real_load(*args, **kwargs)

    monkeypatch.setattr(np, "load", spy)
    for name in ("evil.npy", "evil.npz"):
        with pytest.raises(ReaderError, match=re.escape(name) + ".*allow_pickle=False"):
            load_array(tmp_path / name)
    assert not marker.exists()
    np.savez(tmp_path / "good.npz", a=np.arange(3))
    assert (load_array(tmp_path / "good.npz")["a"] == np.arange(3)).all()
    assert calls and all(c is False for c in calls)


def test_reader_sources_never_allow_pickle():
    for path in READER_FILES:
        text = path.read_text()
        assert not re.search(r"allow_pickle\s*=\s*True", text), path
        assert not re.search(r"\bpickle\.loads?\(", text), path  # only the restricted Unpickler
        assert "np.load(" not in text or path.name == "safe_pickle.py", path


# -- HumanAct12 names ---------------------------------------------------------------------------------
# Fine-class counts of the 1191 real names (sources.md §2.1).
DOC_FINE_COUNTS = {101: 25, 102: 49, 103: 43, 104: 26, 105: 24, 106: 24, 107: 24, 201: 47, 301: 50, 401: 54,
                   402: 40, 501: 27, 502: 43, 503: 11, 504: 3, 505: 4, 601: 45, 602: 45, 603: 47, 604: 43,
                   605: 38, 701: 54, 801: 33, 802: 25, 803: 19, 901: 56, 1001: 28, 1002: 33, 1101: 26,
                   1102: 39, 1103: 41, 1104: 34, 1201: 53, 1202: 38}


def _real_humanact12_names() -> list[str]:
    if not HUMANML3D_INDEX.exists():
        pytest.skip(f"{HUMANML3D_INDEX} is absent (../shared)")
    names = []
    for line in HUMANML3D_INDEX.read_text().splitlines()[1:]:
        source = line.split(",")[0]
        if "/humanact12/" in source:
            names.append(source.rsplit("/", 1)[1])
    return names


def test_real_humanact12_names_parse():
    names = _real_humanact12_names()
    assert len(names) == len(set(names)) == 1191
    parsed = [ha.parse_name(n) for n in names]
    assert collections.Counter(p["fine_code"] for p in parsed) == DOC_FINE_COUNTS
    assert sorted({p["coarse_id"] for p in parsed}) == list(range(12))
    assert sorted({p["fine_id"] for p in parsed}) == list(range(34))
    assert {p["performer"] for p in parsed} == set(range(1, 13))
    assert {p["group"] for p in parsed} == {1, 2, 3} and {p["repetition"] for p in parsed} == {1, 2, 3, 4}
    assert sum(p["end_frame"] - p["start_frame"] + 1 for p in parsed) == 92172
    # ACTOR's fixed slices give the same fields.
    for name, p in zip(names, parsed):
        assert (int(name[1:3]), int(name[4:6]), int(name[7:9]), int(name[10:14]), int(name[15:19]),
                name[20:24]) == (p["performer"], p["group"], p["repetition"], p["start_frame"], p["end_frame"],
                                 p["action_code"])


def test_label_tables():
    assert len(ha.COARSE_NAMES) == 12 and len(ha.FINE_NAMES) == 34
    assert all(code // 100 in ha.COARSE_NAMES for code in ha.FINE_NAMES)
    assert ha.ACTOR_CLASS_NAMES[8] == "turn steering wheel" and ha.ACTOR_CLASS_NAMES[0] == "warm_up"
    p = ha.parse_name("P11G01R02F1812T1847A0402.npy")
    assert ha.coarse_label(p["coarse_id"]) == {"space": "humanact12_coarse", "id": 3, "name": "jump"}
    assert ha.fine_label(p["fine_code"]) == {"space": "humanact12_fine", "id": 10, "name": "jump_vertical"}


@pytest.mark.parametrize("name,why", [
    ("P11G01R02F1812T1847A0402.npz", "malformed"),
    ("p11G01R02F1812T1847A0402.npy", "malformed"),
    ("P11G01R02F1812T1847A402.npy", "malformed"),
    ("P11G01R02F1812T1847.npy", "malformed"),
    ("P11G1R02F1812T1847A0402.npy", "malformed"),
    ("P11G01R02F1812T1847A0402_x.npy", "malformed"),
    ("", "malformed"),
    ("P13G01R02F1812T1847A0402.npy", "performer P is 13"),
    ("P00G01R02F1812T1847A0402.npy", "performer P is 0"),
    ("P11G04R02F1812T1847A0402.npy", "group G is 4"),
    ("P11G01R05F1812T1847A0402.npy", "repetition R is 5"),
    ("P11G01R02F1812T1847A1301.npy", "coarse class"),
    ("P11G01R02F1812T1847A0108.npy", "A0108 is not one of the 34"),
    ("P11G01R02F1847T1812A0402.npy", "before start frame"),
])
def test_humanact12_name_errors(name, why):
    with pytest.raises(ha.HumanAct12NameError) as err:
        ha.parse_name(f"/data/HumanAct12/{name}")
    assert why in str(err.value) and f"/data/HumanAct12/{name}" in str(err.value)


# -- HumanAct12 raw folder ----------------------------------------------------------------------------
def _smpl_like(frames: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(scale=0.4, size=(frames, 24, 3)) + np.array([0.0, 0.9, 3.0])


RAW_CLIPS = [  # performer, group, repetition, action, start, end (None: from T), T
    (11, 1, 2, 402, 1812, 1847, 36),
    (10, 2, 1, 801, 1423, 1477, 40),   # array shorter than the name's range (55)
    (1, 3, 4, 101, 0, None, 7),
    (12, 1, 1, "A1202", 9990, 9999, 10),
]


def _write_raw(folder: Path, dtype=np.float64):
    clips = [{"joints": _smpl_like(t, i), "performer": p, "group": g, "repetition": r, "action": a,
              "start_frame": s, "end_frame": e} for i, (p, g, r, a, s, e, t) in enumerate(RAW_CLIPS)]
    return clips, haw.write_raw_folder(folder, clips, dtype=dtype)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_humanact12_raw_round_trip(tmp_path, dtype):
    clips, names = _write_raw(tmp_path / "HumanAct12", dtype)
    assert names == ["P11G01R02F1812T1847A0402.npy", "P10G02R01F1423T1477A0801.npy",
                     "P01G03R04F0000T0006A0101.npy", "P12G01R01F9990T9999A1202.npy"]
    (tmp_path / "HumanAct12" / "README.txt").write_text("not a clip")
    folder = ha.HumanAct12Folder(tmp_path / "HumanAct12")
    assert folder.names == sorted(names) and len(folder) == 4
    records = {r.clip_id: r for r in folder}
    for clip, name in zip(clips, names):
        rec = records[name[:-4]]
        arr = np.load(tmp_path / "HumanAct12" / name, allow_pickle=False)
        assert arr.dtype == dtype and arr.shape == clip["joints"].shape
        assert rec.joints.dtype == np.float32 and rec.joints.shape == (1, arr.shape[0], 24, 3)
        np.testing.assert_array_equal(rec.joints[0], arr.astype(np.float32))
        assert rec.frames == arr.shape[0] and rec.valid.all() and rec.valid.shape == (1, rec.frames)
        meta = ha.parse_name(name)
        assert rec.labels == [ha.coarse_label(meta["coarse_id"]), ha.fine_label(meta["fine_code"])]
        assert [lab["space"] for lab in rec.labels] == ["humanact12_coarse", "humanact12_fine"]
        assert rec.skeleton == "smpl24" and rec.source == "humanact12" and rec.fps == 20.0 and rec.frame == "canonical"
        assert rec.source_meta["performer"] == clip["performer"] and rec.source_meta["action_code"] == name[20:24]
        assert rec.provenance["path"] == name and rec.provenance["digest"] == file_sha256(tmp_path / "HumanAct12" / name)
        assert rec.provenance["frame_range"] == [0, rec.frames]
        rec.validate()
    short = records["P10G02R01F1423T1477A0801"]
    assert short.frames == 40 and short.source_meta["name_frames"] == 55
    assert any("array length is used" in n for n in short.provenance["notes"])
    assert records["P11G01R02F1812T1847A0402"].labels[1]["name"] == "jump_vertical"
    assert records["P12G01R01F9990T9999A1202"].labels == [
        {"space": "humanact12_coarse", "id": 11, "name": "throw"},
        {"space": "humanact12_fine", "id": 33, "name": "throw_both_hands"}]


def test_humanact12_raw_nonfinite_frames_are_invalid(tmp_path):
    joints = _smpl_like(5, 0)
    joints[2, 3, 1] = np.nan
    name = haw.write_raw_clip(tmp_path, joints, 1, 1, 1, 201)
    rec = ha.read_raw_file(tmp_path / name)
    assert rec.valid.tolist() == [[True, True, False, True, True]]


def test_humanact12_raw_errors_name_the_file(tmp_path):
    np.save(tmp_path / "P01G01R01F0000T0009A0201.npy", np.zeros((10, 22, 3)))
    with pytest.raises(ha.HumanAct12Error, match=r"P01G01R01F0000T0009A0201\.npy: expected shape \(T, 24, 3\)"):
        ha.read_raw_file(tmp_path / "P01G01R01F0000T0009A0201.npy")
    np.save(tmp_path / "P01G01R01F0000T0009A0301.npy", np.zeros((0, 24, 3)))
    with pytest.raises(ha.HumanAct12Error, match="A0301.npy: has no frames"):
        ha.read_raw_file(tmp_path / "P01G01R01F0000T0009A0301.npy")
    np.save(tmp_path / "bad_name.npy", np.zeros((3, 24, 3)))
    with pytest.raises(ha.HumanAct12NameError, match="bad_name.npy: malformed"):
        ha.HumanAct12Folder(tmp_path).read_name("bad_name.npy")
    marker = tmp_path / "PWNED"
    np.save(tmp_path / "P01G01R01F0000T0009A0401.npy", np.array([SystemPayload(marker)], dtype=object),
            allow_pickle=True)
    with pytest.raises(ReaderError, match="A0401.npy: holds a pickled object array"):
        ha.read_raw_file(tmp_path / "P01G01R01F0000T0009A0401.npy")
    assert not marker.exists()
    with pytest.raises(ha.HumanAct12Error, match="not a folder"):
        ha.HumanAct12Folder(tmp_path / "nope")


def test_humanact12_writer_refuses_bad_fields(tmp_path):
    with pytest.raises(ValueError, match="performer"):
        haw.raw_file_name(13, 1, 1, 0, 5, 201)
    with pytest.raises(ValueError, match="start_frame"):
        haw.raw_file_name(1, 1, 1, 10000, 10005, 201)
    with pytest.raises(ValueError, match="not one of the 34"):
        haw.raw_file_name(1, 1, 1, 0, 5, 202)
    with pytest.raises(ValueError, match="already used"):
        haw.write_raw_folder(tmp_path, [{"joints": _smpl_like(3, 0), "performer": 1, "group": 1, "repetition": 1,
                                         "action": 201}] * 2)
    with pytest.raises(ValueError, match=r"\(T, 24, 3\)"):
        haw.write_raw_clip(tmp_path, np.zeros((3, 25, 3)), 1, 1, 1, 201)


# -- geometry -----------------------------------------------------------------------------------------
def test_rodrigues_matches_scipy():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    vecs = np.concatenate([rng.normal(size=(200, 3)) * 1.5, rng.normal(size=(20, 3)) * 1e-6, np.zeros((1, 3)),
                           [[math.pi, 0, 0], [0, -math.pi, 0], [1e-4, 0, 0], [0, 0, 2 * math.pi]]])
    ours = ha.axis_angle_to_matrix(vecs)
    np.testing.assert_allclose(ours, Rotation.from_rotvec(vecs).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(ours @ np.swapaxes(ours, -1, -2), np.broadcast_to(np.eye(3), ours.shape), atol=1e-12)
    assert ha.axis_angle_to_matrix(np.zeros((2, 5, 3))).shape == (2, 5, 3, 3)


# -- HumanAct12 ACTOR pickle --------------------------------------------------------------------------
def _actor_entries(n: int = 5):
    rng = np.random.default_rng(7)
    lengths = [12, 30, 1, 8, 20][:n]
    poses = [rng.normal(scale=0.5, size=(t, 72)) for t in lengths]
    joints = [_smpl_like(t, 100 + i) for i, t in enumerate(lengths)]
    y = [0, 11, 4, 8, 3][:n]
    return poses, joints, y


def test_humanact12poses_round_trip(tmp_path):
    poses, joints, y = _actor_entries()
    path = tmp_path / "HumanAct12Poses" / "humanact12poses.pkl"
    haw.write_actor_pickle(path, poses, joints, y)
    raw = load_pickle(path)
    assert type(raw) is dict and list(raw) == ["poses", "oldposes", "joints3D", "y"] and raw["oldposes"] == []
    assert all(type(v) is list for v in raw.values())
    assert all(type(a) is np.ndarray and a.dtype == np.float64 for a in raw["poses"] + raw["joints3D"])
    assert all(type(v) is int for v in raw["y"])
    reader = ha.HumanAct12Poses(path)
    assert len(reader) == 5 and reader.extra_keys == ["oldposes"]
    for i in range(5):
        rec = reader[i]
        assert rec.clip_id == f"humanact12poses_{i:04d}" and rec.source == "humanact12_actor"
        assert rec.frames == poses[i].shape[0] and rec.skeleton == "smpl24"
        np.testing.assert_array_equal(rec.joints[0], joints[i].astype(np.float32))
        assert rec.labels == [{"space": "humanact12_coarse", "id": y[i], "name": ha.ACTOR_CLASS_NAMES[y[i]]}]
        assert rec.rotations.shape == (1, rec.frames, 24, 3, 3) and rec.rotations.dtype == np.float32
        np.testing.assert_allclose(rec.rotations[0], ha.axis_angle_to_matrix(poses[i].reshape(-1, 24, 3)), atol=1e-6)
        np.testing.assert_allclose(rec.channels["axis_angle"][0], poses[i].reshape(-1, 24, 3), atol=1e-6)
        assert rec.provenance["digest"] == file_sha256(path) and rec.source_meta["actor_y"] == y[i]
    assert reader.read(-1).clip_id == "humanact12poses_0004"
    assert len(ha.read_actor_pickle(path)) == 5 and ha.read_actor_pickle(path, 2).frames == 1
    with pytest.raises(IndexError, match="out of range"):
        reader.read(5)


def test_raw_and_actor_labels_share_one_space(tmp_path):
    """ACTOR's y (coarse - 1) and the raw name's coarse id are the same label."""
    name = haw.write_raw_clip(tmp_path / "raw", _smpl_like(4, 1), 3, 2, 1, 1103)
    raw = ha.read_raw_file(tmp_path / "raw" / name)
    haw.write_actor_pickle(tmp_path / "a.pkl", [np.zeros((4, 72))], [_smpl_like(4, 1)], [int(name[20:22]) - 1])
    actor = ha.HumanAct12Poses(tmp_path / "a.pkl")[0]
    assert actor.labels[0] == raw.labels[0] == {"space": "humanact12_coarse", "id": 10, "name": "boxing"}
    np.testing.assert_array_equal(actor.joints, raw.joints)


def _dump(path: Path, obj) -> Path:
    path.write_bytes(pickle.dumps(obj, protocol=4))
    return path


def test_humanact12poses_errors_name_the_file(tmp_path):
    poses, joints, y = _actor_entries(2)
    p = tmp_path / "humanact12poses.pkl"
    cases = [
        ([1, 2], "expected a pickled dict"),
        ({"poses": poses, "y": y}, "missing key(s) joints3D"),
        ({"poses": poses, "joints3D": joints[:1], "y": y}, "lists differ in length"),
        ({"poses": tuple(poses), "joints3D": joints, "y": np.array(y)}, "key 'y' must be a list"),
    ]
    for obj, why in cases:
        with pytest.raises(ha.HumanAct12Error) as err:
            ha.HumanAct12Poses(_dump(p, obj))
        assert str(p) in str(err.value) and why in str(err.value), (why, str(err.value))
    entry_cases = [
        ({"poses": [poses[0].reshape(-1, 24, 3)], "joints3D": [joints[0]], "y": [0]}, "'poses' must be a (T, 72)"),
        ({"poses": [poses[0]], "joints3D": [joints[0][:, :22]], "y": [0]}, "'joints3D': expected shape (T, 24, 3)"),
        ({"poses": [poses[0]], "joints3D": [joints[1]], "y": [0]}, "'poses' has 12 frames but 'joints3D' has 30"),
        ({"poses": [poses[0]], "joints3D": [joints[0]], "y": [12]}, "'y' must be an int 0-11"),
        ({"poses": [poses[0]], "joints3D": [joints[0]], "y": ["walk"]}, "'y' must be an int 0-11"),
    ]
    for obj, why in entry_cases:
        reader = ha.HumanAct12Poses(_dump(p, obj))
        with pytest.raises(ha.HumanAct12Error) as err:
            reader.read(0)
        assert f"{p}: entry 0" in str(err.value) and why in str(err.value), (why, str(err.value))


def test_humanact12poses_malicious_pickle_refused(tmp_path):
    marker = tmp_path / "PWNED"
    path = tmp_path / "humanact12poses.pkl"
    path.write_bytes(_payload_pickle("os.system", marker, "nested"))
    with pytest.raises(UnsafePickleError, match=re.escape(str(path))):
        ha.HumanAct12Poses(path)
    assert not marker.exists()


# -- UESTC names and splits ---------------------------------------------------------------------------
def _real_uestc_names() -> list[str]:
    if not UESTC_NAMES.exists():
        pytest.skip(f"{UESTC_NAMES} is absent (../shared)")
    return [os.path.basename(line.strip()) for line in UESTC_NAMES.read_text().splitlines() if line.strip()]


def test_uestc_split_has_51_train_and_67_test_subjects():
    assert len(uestc.TRAIN_SUBJECTS) == len(set(uestc.TRAIN_SUBJECTS)) == 51
    assert len(uestc.TEST_SUBJECTS) == 67
    assert set(uestc.TRAIN_SUBJECTS) | set(uestc.TEST_SUBJECTS) == set(range(1, 119))
    assert not set(uestc.TRAIN_SUBJECTS) & set(uestc.TEST_SUBJECTS)
    assert [uestc.split_of(s) for s in (1, 3, 113, 118)] == ["train", "test", "train", "test"]
    with pytest.raises(ValueError, match="out of range"):
        uestc.split_of(119)


def test_real_uestc_names_parse_and_split():
    names = _real_uestc_names()
    assert len(names) == 25600
    parsed = [uestc.parse_name(n) for n in names]
    assert {p["action"] for p in parsed} == set(range(40))
    assert collections.Counter(p["view"] for p in parsed) == {v: 3200 for v in range(1, 9)}
    assert collections.Counter(p["side"] for p in parsed) == {1: 12800, 2: 12800}
    subjects = {p["subject"] for p in parsed}
    assert subjects == set(range(1, 119))
    by_split = collections.defaultdict(set)
    for p in parsed:
        by_split[uestc.split_of(p["subject"])].add(p["subject"])
    assert len(by_split["train"]) == 51 and len(by_split["test"]) == 67
    assert sum(uestc.is_dropped(p["view"], p["side"]) for p in parsed) == 1600
    assert names == sorted(names)  # the real list is in lexicographic order
    assert uestc.parse_name("/home/x/RGBvideo/a13_d3_p102_c1_color.avi") == {"action": 13, "view": 3,
                                                                             "subject": 102, "side": 1}


@pytest.mark.parametrize("name,why", [
    ("a40_d1_p001_c1_color.avi", "action a is 40"),
    ("a0_d0_p001_c1_color.avi", "view d is 0"),
    ("a0_d9_p001_c1_color.avi", "view d is 9"),
    ("a0_d1_p000_c1_color.avi", "subject p is 0"),
    ("a0_d1_p119_c1_color.avi", "subject p is 119"),
    ("a0_d1_p001_c3_color.avi", "side c is 3"),
    ("a0_d1_p001_c1.avi", "malformed"),
    ("a0_d1_p001_c1_depth.avi", "malformed"),
    ("a0_d1_p001_c1_color.mp4", "malformed"),
    ("d1_a0_p001_c1_color.avi", "malformed"),
    ("a-1_d1_p001_c1_color.avi", "malformed"),
    ("", "malformed"),
])
def test_uestc_name_errors(name, why):
    with pytest.raises(uestc.UESTCNameError, match=re.escape(why)):
        uestc.parse_name(name)


def test_a2m18_subset_of_spin49():
    sub = list(range(15)) + [21, 24, 38]
    sub[0], sub[8] = sub[8], sub[0]
    assert list(uestc.A2M18_FROM_SPIN49) == sub and len(uestc.A2M18_NAMES) == 18


# -- UESTC round trip ---------------------------------------------------------------------------------
def _cam(frames: int, rng) -> np.ndarray:
    s = rng.uniform(0.8, 1.3, size=frames)
    return np.stack([s, s * 1.02, rng.normal(scale=0.1, size=frames), rng.normal(scale=0.1, size=frames)], -1)


def _video(action, view, subject, side, frames, num_frames=None, seed=0, first_frame_id=0):
    rng = np.random.default_rng(seed)
    video = {"action": action, "view": view, "subject": subject, "side": side,
             "pose": rng.normal(scale=0.4, size=(frames, 72)), "joints3d": rng.normal(scale=0.5, size=(frames, 49, 3)),
             "orig_cam": _cam(frames, rng), "frame_ids": np.arange(first_frame_id, first_frame_id + frames)}
    if num_frames is not None:
        video["num_frames"] = num_frames
    return video


def _actor_translation(orig_cam, joints49):
    """ACTOR's construction as described in sources.md §3.3, written out directly: per frame the
    depth f * h3d / h2d from the joints' 3-D and weak-perspective 2-D bounding boxes."""
    out = []
    for cam, joints in zip(orig_cam.astype(np.float64), joints49.astype(np.float64)):
        target = (cam[0] * (joints[:, :2] + cam[2:4]) + 1) * 0.5 * 540
        h3 = np.linalg.norm(joints[:, :2].max(0) - joints[:, :2].min(0))
        h2 = np.linalg.norm(target.max(0) - target.min(0))
        out.append([cam[2], cam[3], 500 * h3 / h2])
    out = np.array(out)
    return out - out[0]


def _rot_y(deg: float) -> np.ndarray:
    t = math.radians(deg)
    return np.array([[math.cos(t), 0, math.sin(t)], [0, 1, 0], [-math.sin(t), 0, math.cos(t)]])


UESTC_VIDEOS = [
    _video(0, 1, 1, 1, 20, seed=1),                        # train subject, side 1
    _video(13, 3, 102, 1, 15, num_frames=10, seed=2),      # clip trimmed to num_frames_min
    _video(39, 4, 3, 2, 12, num_frames=40, seed=3, first_frame_id=5),  # side 2 view 4, VIBE shorter
    _video(5, 7, 118, 2, 9, seed=4),                       # side 2 view 7
    _video(7, 8, 2, 2, 11, seed=5),                        # side 2 view 8: dropped
    _video(7, 8, 2, 1, 11, seed=6),                        # side 1 view 8: kept
    _video(2, 1, 50, 1, 6, num_frames=0, seed=7),          # no frames: dropped
]


@pytest.fixture
def uestc_root(tmp_path) -> Path:
    root = tmp_path / "uestc"
    uw.write_uestc_actor(root, uw.sorted_by_name(UESTC_VIDEOS))
    return root


def test_uestc_layout_written(uestc_root):
    names = (uestc_root / "info" / "names.txt").read_text().splitlines()
    assert names == sorted(names) and len(names) == len(UESTC_VIDEOS)
    assert "a39_d4_p003_c2_color.avi" in names
    assert (uestc_root / "info" / "action_classes.txt").read_text().splitlines() == list(uestc.CLASS_NAMES)
    counts = [int(x) for x in (uestc_root / "info" / "num_frames_min.txt").read_text().split()]
    assert len(counts) == len(names)
    data = load_pickle(uestc_root / "vibe_cache_refined.pkl")
    assert type(data) is dict and list(data) == list(uw.PICKLE_KEYS)
    assert all(type(v) is list and len(v) == len(names) for v in data.values())
    assert data["joints3d"][0].dtype == np.float32 and data["frame_ids"][0].dtype == np.int64


def test_uestc_round_trip(uestc_root):
    reader = uestc.UESTCReader(uestc_root)
    assert len(reader) == 7
    report = reader.report()
    assert report["videos"] == 7 and report["kept"] == 5 and report["dropped"] == 2
    assert {d["name"] for d in reader.dropped} == {"a7_d8_p002_c2_color.avi", "a2_d1_p050_c1_color.avi"}
    assert any("side 2 view 8" in k for k in report["dropped_reasons"]) and sum(report["dropped_reasons"].values()) == 2
    records = {r.clip_id: r for r in reader}
    assert len(records) == 5
    for video in UESTC_VIDEOS:
        name = uw.video_name(video["action"], video["view"], video["subject"], video["side"])
        cid = name[: -len("_color.avi")]
        if (video["view"], video["side"]) == (8, 2) or video.get("num_frames") == 0:
            assert cid not in records
            with pytest.raises(uestc.DroppedClipError, match=re.escape(name)):
                reader.read(reader.names.index(name))
            continue
        rec = records[cid]
        frames = video["joints3d"].shape[0]
        n = min(video.get("num_frames", frames), frames)
        assert rec.frames == n and rec.valid.all()
        cam = video["orig_cam"].astype(np.float32)
        joints49 = video["joints3d"].astype(np.float32)
        trans = _actor_translation(cam, joints49)[:n]
        rot = np.eye(3) if video["side"] == 1 else _rot_y(-45 * video["view"])
        want = (joints49[:n].astype(np.float64) @ rot.T + (trans @ rot.T)[:, None])[:, list(uestc.A2M18_FROM_SPIN49)]
        np.testing.assert_allclose(rec.joints[0], want, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(rec.root[0], trans @ rot.T, rtol=1e-5, atol=1e-5)
        assert rec.joints.shape == (1, n, 18, 3) and rec.joints.dtype == np.float32 and rec.root.dtype == np.float32
        np.testing.assert_array_equal(rec.root[0, 0], 0)
        assert rec.labels == [{"space": "uestc", "id": video["action"], "name": uestc.CLASS_NAMES[video["action"]]}]
        meta = rec.source_meta
        assert (meta["action"], meta["view"], meta["subject"], meta["side"]) == (
            video["action"], video["view"], video["subject"], video["side"])
        assert meta["split"] == ("train" if video["subject"] in uestc.TRAIN_SUBJECTS else "test")
        assert rec.skeleton == "a2m18" and rec.source == "uestc" and rec.provenance["path"] == "vibe_cache_refined.pkl"
        assert rec.provenance["digest"] == file_sha256(uestc_root / "vibe_cache_refined.pkl")
        first = int(video["frame_ids"][0])
        assert rec.provenance["frame_range"] == [first, first + n]
        rec.validate()
    # SMPL rotations: side-2 global orientation rotated, other joints untouched.
    i = reader.names.index("a39_d4_p003_c2_color.avi")
    mats = reader.smpl_rotations(i)
    pose = UESTC_VIDEOS[2]["pose"].astype(np.float32).reshape(-1, 24, 3)[:12]
    np.testing.assert_allclose(mats[:, 0], _rot_y(-180) @ ha.axis_angle_to_matrix(pose[:, 0]), atol=1e-5)
    np.testing.assert_allclose(mats[:, 1:], ha.axis_angle_to_matrix(pose[:, 1:]), atol=1e-5)


def test_uestc_spin49_keeps_all_joints(uestc_root):
    reader = uestc.UESTCReader(uestc_root, joint_set="spin49")
    a2m = uestc.UESTCReader(uestc_root)
    i = reader.kept[0]
    full, sub = reader.read(i), a2m.read(i)
    assert full.skeleton == "spin49" and full.joints.shape[2] == 49
    np.testing.assert_array_equal(full.joints[:, :, list(uestc.A2M18_FROM_SPIN49)], sub.joints)


def test_uestc_full_real_name_list_drops_1600(tmp_path):
    names = _real_uestc_names()
    zeros = {"pose": np.zeros((1, 72)), "joints3d": np.zeros((1, 49, 3)), "orig_cam": np.array([[1.0, 1.0, 0, 0]])}
    uw.write_uestc_actor(tmp_path / "uestc", [{"name": n, **zeros} for n in names])
    reader = uestc.UESTCReader(tmp_path / "uestc")
    report = reader.report()
    assert report["videos"] == 25600 and report["dropped"] == 1600 and report["kept"] == 24000
    assert report["names_sorted"]
    assert all("side 2 view 8" in d["reason"] and "_d8_" in d["name"] and "_c2_" in d["name"] for d in reader.dropped)
    per_split = collections.Counter(uestc.split_of(uestc.parse_name(n)["subject"]) for n in names
                                    if not ("_d8_" in n and "_c2_" in n))
    assert report["kept_per_split"] == dict(per_split)
    kept_subjects = {reader.info[i]["subject"] for i in reader.kept}
    assert len({s for s in kept_subjects if uestc.split_of(s) == "train"}) == 51
    assert len({s for s in kept_subjects if uestc.split_of(s) == "test"}) == 67
    rec = reader.read(reader.kept[-1])
    assert rec.frames == 1 and rec.clip_id == names[reader.kept[-1]][:-10]


def test_uestc_errors_name_the_file(tmp_path):
    root = tmp_path / "uestc"
    videos = [_video(0, 1, 1, 1, 5, seed=1), _video(1, 2, 3, 2, 6, seed=2)]

    def fresh():
        uw.write_uestc_actor(root, videos)

    def expect(why, path):
        with pytest.raises(uestc.UESTCError) as err:
            uestc.UESTCReader(root)
        assert why in str(err.value) and str(path) in str(err.value), str(err.value)

    fresh()
    names = root / "info" / "names.txt"
    names.write_text("a0_d1_p001_c1_color.avi\na1_d2_p3_c2.avi\n")
    expect("names.txt line 2: malformed UESTC video name", names)
    names.write_text("a0_d1_p001_c1_color.avi\n\na1_d2_p003_c2_color.avi\n")
    expect("names.txt line 2: malformed", names)
    fresh()
    counts = root / "info" / "num_frames_min.txt"
    counts.write_text("5\n")
    expect("has 1 counts but info/names.txt has 2 names", counts)
    counts.write_text("5\nsix\n")
    expect("line 2: expected an integer frame count", counts)
    fresh()
    classes = root / "info" / "action_classes.txt"
    classes.write_text("a\nb\n")
    expect("expected 40 class names, got 2", classes)
    fresh()
    pkl = root / "vibe_cache_refined.pkl"
    data = load_pickle(pkl)
    _dump(pkl, {k: v for k, v in data.items() if k != "orig_cam"})
    expect("missing key(s) orig_cam", pkl)
    _dump(pkl, {**data, "pose": data["pose"][:1]})
    expect("key 'pose' has 1 entries but info/names.txt has 2 names", pkl)
    _dump(pkl, [1, 2])
    expect("expected a pickled dict of lists", pkl)
    os.remove(pkl)
    expect("missing", pkl)
    os.remove(names)
    expect("missing", names)
    # per-entry problems surface when that entry is read
    fresh()
    _dump(pkl, {**data, "joints3d": [data["joints3d"][0], data["joints3d"][1][:, :25]]})
    reader = uestc.UESTCReader(root)
    reader.read(0)
    with pytest.raises(uestc.UESTCError, match=re.escape(f"{pkl}: 'joints3d' entry 1 (a1_d2_p003_c2_color.avi): "
                                                         "expected shape (T, 49, 3), got (6, 25, 3)")):
        reader.read(1)
    _dump(pkl, {**data, "orig_cam": [data["orig_cam"][0][:3], data["orig_cam"][1]]})
    with pytest.raises(uestc.UESTCError, match="'orig_cam' has 3 frames but 'joints3d' has 5"):
        uestc.UESTCReader(root).read(0)
    with pytest.raises(uestc.UESTCError, match="not a folder"):
        uestc.UESTCReader(tmp_path / "nope")


def test_uestc_malicious_pickle_refused(tmp_path):
    root = tmp_path / "uestc"
    uw.write_uestc_actor(root, [_video(0, 1, 1, 1, 5)])
    marker = tmp_path / "PWNED"
    pkl = root / "vibe_cache_refined.pkl"
    evil = {"pose": [np.zeros((5, 72))], "joints3d": [np.zeros((5, 49, 3))], "orig_cam": [EvalPayload(marker)]}
    pkl.write_bytes(pickle.dumps(evil, protocol=4))
    with pytest.raises(UnsafePickleError) as err:
        uestc.UESTCReader(root)
    assert not marker.exists()
    assert str(pkl) in str(err.value) and "builtins.eval" in str(err.value)


def test_translation_closed_form_matches_bbox_construction():
    rng = np.random.default_rng(11)
    cam = _cam(50, rng)
    cam[::7, 0] *= -1  # a negative scale: the bounding-box form uses |sx| too
    joints = rng.normal(size=(50, 49, 3))
    np.testing.assert_allclose(uestc.translation_from_orig_cam(cam), _actor_translation(cam, joints), rtol=1e-10)


def test_frontal_rotation():
    np.testing.assert_array_equal(uestc.frontal_rotation(5, 1), np.eye(3))
    for view in range(1, 8):
        np.testing.assert_allclose(uestc.frontal_rotation(view, 2), _rot_y(-45 * view), atol=1e-12)
    with pytest.raises(ValueError, match="moving camera"):
        uestc.frontal_rotation(8, 2)
    # -90 degrees about +y takes +x to +z
    np.testing.assert_allclose(uestc.frontal_rotation(2, 2) @ [1, 0, 0], [0, 0, 1], atol=1e-12)


def test_uestc_writer_refuses_bad_input(tmp_path):
    with pytest.raises(ValueError, match="joints3d must have shape"):
        bad = _video(0, 1, 1, 1, 5)
        uw.write_uestc_actor(tmp_path, [{**bad, "joints3d": np.zeros((5, 18, 3)), "pose": np.zeros((5, 72)),
                                         "orig_cam": np.zeros((5, 4)), "frame_ids": np.arange(5)}])
    with pytest.raises(ValueError, match="duplicate"):
        uw.write_uestc_actor(tmp_path, [_video(0, 1, 1, 1, 5), _video(0, 1, 1, 1, 5)])
    with pytest.raises(uestc.UESTCNameError):
        uw.video_name(40, 1, 1, 1)
    with pytest.raises(ValueError, match="40 class names"):
        uw.write_uestc_actor(tmp_path, [_video(0, 1, 1, 1, 5)], class_names=["x"])

