"""Focused unit tests of the engine's building blocks (no CLI, no end-to-end runs).

Covers pipeline/digest.py, codec.py, schema.py, params.py, config.py, codedigest.py, cas.py,
lock.py, keys.unit_key, stage.py (declaration errors) and dag.py (wiring errors).
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Literal, Optional

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline import cas as cas_module
from pipeline.cas import BlobStore
from pipeline.codec import decode, encode
from pipeline.codedigest import changed_files, code_digest
from pipeline.config import load_config
from pipeline.dag import Dag, Source
from pipeline.digest import canonical_json, digest_json, merkle_root, sha256_bytes
from pipeline.errors import ConfigError, DagError, SchemaError, StoreLockedError
from pipeline.keys import unit_key
from pipeline.lock import StoreLock
from pipeline.params import bind_params, params_to_json
from pipeline.schema import ANY_JSON, Array, Json, Schema
from pipeline.stage import Input, stage

REPO = Path(__file__).resolve().parent.parent
HEX = "0123456789abcdef"


# =========================================================================================
# digest.py
# =========================================================================================

def test_canonical_json_sorts_keys_at_every_level_and_has_no_whitespace():
    value = {"b": 1, "a": {"z": [1, 2], "y": None}, "c": "x y"}
    assert canonical_json(value) == '{"a":{"y":null,"z":[1,2]},"b":1,"c":"x y"}'


def test_canonical_json_is_independent_of_insertion_order():
    one = {"x": 1, "y": {"p": 1, "q": 2}}
    two = {"y": {"q": 2, "p": 1}, "x": 1}
    assert canonical_json(one) == canonical_json(two)
    assert digest_json(one) == digest_json(two)


def test_canonical_json_writes_utf8_not_escapes():
    assert canonical_json({"clip": "café/日本"}) == '{"clip":"café/日本"}'


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"),
                                 {"a": [1.0, float("nan")]}, [{"deep": (float("inf"),)}]])
def test_canonical_json_refuses_non_finite_floats(bad):
    with pytest.raises(ValueError, match="non-finite"):
        canonical_json(bad)


def test_canonical_json_names_the_path_of_a_nan():
    with pytest.raises(ValueError, match=r"\$\.a\[1\]"):
        canonical_json({"a": [1.0, float("nan")]})


def test_canonical_json_refuses_non_string_keys():
    # json.dumps would silently turn 1 into "1" and make {1: x} and {"1": x} collide.
    with pytest.raises(TypeError):
        canonical_json({1: "x"})


def test_canonical_json_tuple_equals_list():
    assert canonical_json((1, 2, (3, "a"))) == canonical_json([1, 2, [3, "a"]]) == '[1,2,[3,"a"]]'
    assert digest_json({"k": (1, 2)}) == digest_json({"k": [1, 2]})


def test_canonical_json_float_shortest_repr():
    assert canonical_json([0.1, 1.0, 1e-7]) == "[0.1,1.0,1e-07]"


def test_digest_json_is_sha256_of_canonical_text():
    value = {"b": [1, 2], "a": "é"}
    assert digest_json(value) == hashlib.sha256(canonical_json(value).encode("utf-8")).hexdigest()
    assert sha256_bytes(b"abc") == hashlib.sha256(b"abc").hexdigest()


def _d(ch: str) -> str:
    return ch * 64


def test_merkle_root_is_order_independent():
    pairs = [("c1", _d("a")), ("c2", _d("b")), ("c3", _d("c"))]
    assert merkle_root(pairs) == merkle_root(list(reversed(pairs))) == merkle_root(iter(pairs[1:] + pairs[:1]))


def test_merkle_root_is_sensitive_to_membership():
    pairs = [("c1", _d("a")), ("c2", _d("b"))]
    base = merkle_root(pairs)
    assert merkle_root(pairs + [("c3", _d("c"))]) != base  # added
    assert merkle_root(pairs[:1]) != base  # removed
    assert merkle_root([("c1", _d("a")), ("c9", _d("b"))]) != base  # renamed member
    assert merkle_root([]) != base


def test_merkle_root_is_sensitive_to_one_digest():
    pairs = [("c1", _d("a")), ("c2", _d("b"))]
    changed = [("c1", _d("a")), ("c2", _d("b")[:-1] + "c")]
    assert merkle_root(pairs) != merkle_root(changed)
    # swapping digests between members is a different membership
    assert merkle_root(pairs) != merkle_root([("c1", _d("b")), ("c2", _d("a"))])


# =========================================================================================
# keys.unit_key
# =========================================================================================

def _reference_key(static, unit, ports):
    return digest_json({"inputs": ports, "static": static, "unit": unit})


@pytest.mark.parametrize("unit, ports", [
    ("c0", {"joints": _d("1")}),
    ("*", {}),
    ("subj/clip 01", {"b": _d("2"), "a": _d("3"), "meta": None}),
    ("café/日本語_クリップ", {"joints": _d("4"), "opt": None}),
    ("emoji 😀 \u2028 tab\tquote\" back\\slash", {"p": None}),
    ("ctrl\x01\x7f", {"é port": _d("5"), "Z": _d("6"), "a": None}),
])
def test_unit_key_matches_documented_digest(unit, ports):
    static = _d("f")
    assert unit_key(static, unit, ports) == _reference_key(static, unit, ports)


def test_unit_key_depends_on_each_ingredient():
    base = unit_key(_d("f"), "c0", {"p": _d("1")})
    assert unit_key(_d("e"), "c0", {"p": _d("1")}) != base
    assert unit_key(_d("f"), "c1", {"p": _d("1")}) != base
    assert unit_key(_d("f"), "c0", {"p": _d("2")}) != base
    assert unit_key(_d("f"), "c0", {"p": None}) != base
    assert unit_key(_d("f"), "c0", {"q": _d("1")}) != base


_text = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=12)
_digest = st.one_of(st.none(), st.text(alphabet=HEX, min_size=64, max_size=64))


@settings(max_examples=200, deadline=None)
@given(static=st.text(alphabet=HEX, min_size=64, max_size=64), unit=_text,
       ports=st.dictionaries(_text, _digest, max_size=4))
def test_unit_key_matches_documented_digest_property(static, unit, ports):
    assert unit_key(static, unit, ports) == _reference_key(static, unit, ports)


# =========================================================================================
# codec.py
# =========================================================================================

def test_codec_ndarray_round_trip():
    arr = np.arange(24, dtype=np.float32).reshape(2, 3, 4) / 7
    data, codec = encode(arr)
    assert codec == "npy"
    back = decode(data)
    assert isinstance(back, np.ndarray)
    assert back.dtype == arr.dtype and back.shape == arr.shape
    np.testing.assert_array_equal(back, arr)


def test_codec_json_round_trip():
    value = {"b": [1, 2.5, None, True], "a": "é", "n": {"x": (1, 2)}}
    data, codec = encode(value)
    assert codec == "json"
    assert data == canonical_json(value).encode("utf-8")
    assert decode(data) == {"b": [1, 2.5, None, True], "a": "é", "n": {"x": [1, 2]}}
    for scalar in ("text", 3, 1.5, None, [1, "x"]):
        assert decode(encode(scalar)[0]) == scalar


def test_codec_record_round_trip():
    record = {"mean": np.ones((3, 2), np.float32), "idx": np.arange(5, dtype=np.int64),
              "frames": 120, "clips": ["a", "b"], "meta": {"fps": 30.0}}
    data, codec = encode(record)
    assert codec == "npz"
    back = decode(data)
    assert set(back) == set(record)
    for k in ("mean", "idx"):
        assert back[k].dtype == record[k].dtype
        np.testing.assert_array_equal(back[k], record[k])
    assert back["frames"] == 120 and back["clips"] == ["a", "b"] and back["meta"] == {"fps": 30.0}


def test_codec_record_of_only_arrays_round_trip():
    record = {"x": np.zeros((2,), np.uint8)}
    back = decode(encode(record)[0])
    assert list(back) == ["x"]
    np.testing.assert_array_equal(back["x"], record["x"])


def test_codec_encoding_is_deterministic():
    arr = np.linspace(0, 1, 30, dtype=np.float64).reshape(5, 6)
    assert encode(arr)[0] == encode(arr.copy())[0]
    # memory layout does not leak into the bytes
    assert encode(np.asfortranarray(arr))[0] == encode(arr)[0]
    assert encode(arr[:, ::2])[0] == encode(np.ascontiguousarray(arr[:, ::2]))[0]
    rec = {"a": arr, "b": np.arange(3), "meta": {"x": 1, "y": [1, 2]}, "n": 3}
    assert encode(rec)[0] == encode(rec)[0]
    assert encode({"k": 1, "j": 2})[0] == encode({"j": 2, "k": 1})[0]


def test_codec_record_bytes_do_not_depend_on_key_order():
    a, b = np.arange(6, dtype=np.int32), np.ones((2, 2), np.float32)
    one = {"a": a, "b": b, "meta": {"p": 1, "q": [1, 2]}, "count": 2}
    two = {"count": 2, "meta": {"q": [1, 2], "p": 1}, "b": b.copy(), "a": a.copy()}
    assert list(one) != list(two)
    assert encode(one) == encode(two)


def test_codec_bytes_identical_across_processes():
    script = textwrap.dedent("""
        import sys, numpy as np
        from pipeline.codec import encode
        rec = {"z": np.arange(6, dtype=np.float32).reshape(2, 3), "a": np.array([1, 2]),
               "meta": {"k": [1, 2], "b": "é"}, "n": 1}
        sys.stdout.write(encode(rec)[0].hex())
    """)
    outs = set()
    for seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                              env=env, cwd=REPO, timeout=60, check=True)
        outs.add(proc.stdout)
    local = {"z": np.arange(6, dtype=np.float32).reshape(2, 3), "a": np.array([1, 2]),
             "meta": {"k": [1, 2], "b": "é"}, "n": 1}
    outs.add(encode(local)[0].hex())
    assert len(outs) == 1


def test_codec_refuses_object_arrays():
    obj = np.array([{"a": 1}, None], dtype=object)
    with pytest.raises(TypeError, match="object"):
        encode(obj)
    with pytest.raises(TypeError, match="object"):
        encode({"x": np.zeros(2), "bad": obj})


def test_codec_reserved_field_name():
    with pytest.raises(ValueError, match="__json__"):
        encode({"__json__": np.zeros(2)})


# =========================================================================================
# schema.py
# =========================================================================================

JOINTS = Array("float32", ("T", "J", 3))


def test_array_accepts_matching_value():
    JOINTS.check(np.zeros((10, 22, 3), np.float32), "x", {})
    Array("int64", (None, 2)).check(np.zeros((7, 2), np.int64), "x", {})


def test_array_wrong_dtype_names_field():
    with pytest.raises(SchemaError, match=r"^motion\.joints: expected dtype float32, got float64"):
        JOINTS.check(np.zeros((10, 22, 3)), "motion.joints", {})


def test_array_wrong_ndim_names_field():
    with pytest.raises(SchemaError, match=r"^motion\.joints: expected 3 dims"):
        JOINTS.check(np.zeros((10, 22), np.float32), "motion.joints", {})


def test_array_fixed_axis_mismatch_names_field_and_axis():
    with pytest.raises(SchemaError, match=r"^motion\.joints: axis 2 must be 3"):
        JOINTS.check(np.zeros((10, 22, 4), np.float32), "motion.joints", {})


def test_array_not_an_ndarray():
    with pytest.raises(SchemaError, match=r"^m\.j: expected an ndarray, got list"):
        JOINTS.check([[1.0]], "m.j", {})


def test_array_symbolic_dimension_binds_and_checks():
    symbols: dict[str, int] = {}
    JOINTS.check(np.zeros((10, 22, 3), np.float32), "a", symbols)
    assert symbols == {"T": 10, "J": 22}
    Array("float32", ("J", 3)).check(np.zeros((22, 3), np.float32), "b", symbols)
    with pytest.raises(SchemaError, match=r"^c: axis 0 \(J\) is 21 but J=22 elsewhere"):
        Array("float32", ("J", 3)).check(np.zeros((21, 3), np.float32), "c", symbols)


def test_array_none_dimension_accepts_any_size():
    spec = Array("float32", (None, 3))
    for n in (0, 1, 99):
        spec.check(np.zeros((n, 3), np.float32), "x", {})


def test_schema_body_validation():
    schema = Schema(name="joints", version="1", body=JOINTS)
    schema.validate(np.zeros((4, 2, 3), np.float32))
    with pytest.raises(SchemaError, match=r"^joints: expected dtype"):
        schema.validate(np.zeros((4, 2, 3), np.int32))
    with pytest.raises(SchemaError, match=r"^joints: expected an ndarray"):
        schema.validate({"a": 1})


STATS = Schema(name="stats", version="1",
               fields={"mean": Array("float32", ("J", 3)), "std": Array("float32", ("J", 3)),
                       "frames": Json(), "note": Json()},
               optional=frozenset({"note"}))


def _stats(**over):
    value = {"mean": np.zeros((5, 3), np.float32), "std": np.ones((5, 3), np.float32),
             "frames": 10, "note": "ok"}
    value.update(over)
    return {k: v for k, v in value.items() if v is not _DROP}


_DROP = object()


def test_schema_record_valid_and_optional_field():
    STATS.validate(_stats())
    STATS.validate(_stats(note=_DROP))  # optional field may be absent


def test_schema_record_missing_field_named():
    with pytest.raises(SchemaError, match=r"^stats\.std: required field is missing"):
        STATS.validate(_stats(std=_DROP))


def test_schema_record_unexpected_field_named():
    with pytest.raises(SchemaError, match=r"^stats: unexpected field\(s\) extra, zzz"):
        STATS.validate(_stats(zzz=1, extra=2))


def test_schema_record_bad_field_named():
    with pytest.raises(SchemaError, match=r"^stats\.std: axis 0 \(J\) is 4 but J=5"):
        STATS.validate(_stats(std=np.ones((4, 3), np.float32)))
    with pytest.raises(SchemaError, match=r"^stats\.note: set is not JSON-compatible"):
        STATS.validate(_stats(note={1, 2}))


def test_schema_record_not_a_dict():
    with pytest.raises(SchemaError, match=r"^stats: expected a record"):
        STATS.validate([1, 2])


def test_json_schema_paths():
    ANY_JSON.validate({"a": [1, 2.0, None, True, "s", (1,)]})
    with pytest.raises(SchemaError, match=r"^json\.a\[1\]: ndarray is not JSON-compatible"):
        ANY_JSON.validate({"a": [1, np.zeros(2)]})
    with pytest.raises(SchemaError, match=r"^json\.a: key 3 is not a string"):
        ANY_JSON.validate({"a": {3: "x"}})


# =========================================================================================
# params.py
# =========================================================================================

@dataclasses.dataclass(frozen=True)
class AllParams:
    n: int = 1
    scale: float = 1.0
    flag: bool = False
    label: str = "x"
    sizes: list[int] = dataclasses.field(default_factory=list)
    weights: tuple[float, ...] = ()
    pair: tuple[int, str] = (0, "")
    mode: Literal["fast", "slow"] = "fast"
    limit: Optional[int] = None
    cap: int | None = None


@dataclasses.dataclass(frozen=True)
class LiteralInts:
    k: Literal[1, 2, 3] = 1


def test_bind_params_defaults():
    p = bind_params(AllParams, {}, "params.center")
    assert p == AllParams()


def test_bind_params_coerces_every_supported_type():
    p = bind_params(AllParams, {
        "n": 3, "scale": 2, "flag": True, "label": "hi", "sizes": [1, 2, 3],
        "weights": [0.5, 1], "pair": [7, "b"], "mode": "slow", "limit": 5, "cap": 9,
    }, "params.center")
    assert p.n == 3 and type(p.n) is int
    assert p.scale == 2.0 and type(p.scale) is float
    assert p.flag is True
    assert p.label == "hi"
    assert p.sizes == [1, 2, 3] and isinstance(p.sizes, list)
    assert p.weights == (0.5, 1.0) and isinstance(p.weights, tuple) and type(p.weights[1]) is float
    assert p.pair == (7, "b") and isinstance(p.pair, tuple)
    assert p.mode == "slow"
    assert p.limit == 5 and p.cap == 9
    assert params_to_json(p)["weights"] == [0.5, 1.0]
    assert params_to_json(p)["pair"] == [7, "b"]


def test_bind_params_optional_accepts_none():
    p = bind_params(AllParams, {"limit": None, "cap": None}, "params.center")
    assert p.limit is None and p.cap is None


def test_bind_params_unknown_key_names_it():
    with pytest.raises(ConfigError, match=r"^params\.center\.bogus: unknown parameter \(known: cap, flag,"):
        bind_params(AllParams, {"bogus": 1}, "params.center")


@pytest.mark.parametrize("key, value, expected", [
    ("n", "two", r"params\.center\.n must be an integer, got str 'two'"),
    ("n", 1.5, r"params\.center\.n must be an integer"),
    ("n", True, r"params\.center\.n must be an integer, got bool True"),
    ("scale", "1", r"params\.center\.scale must be a number"),
    ("scale", False, r"params\.center\.scale must be a number, got bool"),
    ("flag", 1, r"params\.center\.flag must be true or false"),
    ("label", 3, r"params\.center\.label must be a string"),
    ("sizes", 3, r"params\.center\.sizes must be a list"),
    ("sizes", [1, "x"], r"params\.center\.sizes\[1\] must be an integer"),
    ("sizes", [1, True], r"params\.center\.sizes\[1\] must be an integer"),
    ("weights", ["a"], r"params\.center\.weights\[0\] must be a number"),
    ("pair", [1, 2, 3], r"params\.center\.pair must have 2 items, got 3"),
    ("pair", ["a", "b"], r"params\.center\.pair\[0\] must be an integer"),
    ("mode", "medium", r"params\.center\.mode must be one of 'fast', 'slow', got 'medium'"),
    ("limit", "5", r"params\.center\.limit must be an integer"),
    ("cap", True, r"params\.center\.cap must be an integer"),
])
def test_bind_params_wrong_type_names_key(key, value, expected):
    with pytest.raises(ConfigError, match=expected):
        bind_params(AllParams, {key: value}, "params.center")


def test_bind_params_keeps_file_prefix():
    with pytest.raises(ConfigError, match=r"^pipeline\.toml: params\.center\.n must be an integer"):
        bind_params(AllParams, {"n": "x"}, "pipeline.toml: params.center")


def test_bind_params_literal_of_ints():
    assert bind_params(LiteralInts, {"k": 2}, "params.s").k == 2
    with pytest.raises(ConfigError, match=r"params\.s\.k must be one of 1, 2, 3"):
        bind_params(LiteralInts, {"k": 4}, "params.s")


@pytest.mark.parametrize("value", [True, 1.0])
def test_bind_params_literal_refuses_bool_and_float_for_int_choices(value):
    with pytest.raises(ConfigError, match=r"params\.s\.k"):
        bind_params(LiteralInts, {"k": value}, "params.s")


@dataclasses.dataclass(frozen=True)
class RequiredParams:
    n: int
    label: str = "x"


def test_bind_params_required_field_given():
    assert bind_params(RequiredParams, {"n": 4}, "params.center") == RequiredParams(n=4)


def test_bind_params_missing_required_field_is_config_error():
    with pytest.raises(ConfigError, match=r"params\.center\.n"):
        bind_params(RequiredParams, {}, "params.center")


# =========================================================================================
# config.py
# =========================================================================================

def _write_toml(folder: Path, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "pipeline.toml"
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


VALID_TOML = """
    [store]
    path = "store"
    [executor]
    kind = "serial"
    workers = 3
    batch_size = 4
    [run]
    dag = "demo"
    keep_going = false
    [engine]
    python_path = ["code"]
    env_libraries = ["numpy"]
    [sources.raw]
    path = "raw"
    [params.center]
    scale = 2.0
    axes = [0, 2]
"""


def test_load_config_valid(tmp_path, monkeypatch):
    proj = tmp_path / "proj"
    (proj / "raw").mkdir(parents=True)
    path = _write_toml(proj, VALID_TOML)
    elsewhere = tmp_path / "elsewhere"
    (elsewhere / "raw").mkdir(parents=True)
    monkeypatch.chdir(elsewhere)  # relative paths must resolve against the toml, not the cwd
    cfg = load_config(Path(os.path.relpath(path, elsewhere)))
    root = proj.resolve()
    assert cfg.path == root / "pipeline.toml"
    assert cfg.root == root
    assert cfg.store == root / "store"
    assert cfg.executor == "serial" and cfg.workers == 3 and cfg.batch_size == 4
    assert cfg.effective_workers() == 3
    assert cfg.dag == "demo" and cfg.keep_going is False
    assert cfg.python_path == [root / "code"]
    assert cfg.env_libraries == ["numpy"]
    assert cfg.sources == {"raw": root / "raw"}
    assert cfg.params == {"center": {"scale": 2.0, "axes": [0, 2]}}


def test_load_config_defaults(tmp_path):
    cfg = load_config(_write_toml(tmp_path, ""))
    assert cfg.store == tmp_path.resolve() / ".motionpipe"
    assert cfg.executor == "process" and cfg.workers == 0 and cfg.batch_size == 0
    assert cfg.keep_going is True and cfg.sources == {} and cfg.params == {}
    assert cfg.effective_workers() >= 1


def test_load_config_missing_source_resolves_against_toml_folder(tmp_path, monkeypatch):
    proj = tmp_path / "proj"
    path = _write_toml(proj, '[sources.raw]\npath = "raw"\n')
    (tmp_path / "raw").mkdir()  # exists next to the cwd, but not next to the toml
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    msg = str(exc.value)
    assert msg.startswith("pipeline.toml: sources.raw.path")
    assert str(proj.resolve() / "raw") in msg and "does not exist" in msg


@pytest.mark.parametrize("text, needles", [
    ("[bogus]\nx = 1\n", ["'bogus'", "unknown key"]),
    ("[executor]\nthreads = 2\n", ["executor.threads", "unknown key"]),
    ('[executor]\nworkers = "two"\n', ["executor.workers must be an integer, got str 'two'"]),
    ("[executor]\nworkers = true\n", ["executor.workers must be an integer"]),
    ("[executor]\nworkers = -1\n", ["executor.workers must be >= 0"]),
    ('[executor]\nkind = "thread"\n', ["executor.kind", "'thread'", "serial, process"]),
    ('[run]\nkeep_going = "yes"\n', ["run.keep_going must be true or false"]),
    ('[engine]\npython_path = "code"\n', ["engine.python_path must be a list"]),
    ("[engine]\npython_path = [1]\n", ["engine.python_path[0] must be a string"]),
    ('[sources.raw]\npath = "nope"\n', ["sources.raw.path", "does not exist"]),
    ("[sources.raw]\npattern = \"*\"\n", ["sources.raw.pattern", "unknown key"]),
    ("[sources.raw]\n", ["sources.raw.path is missing"]),
    ("[sources.raw]\npath = 3\n", ["sources.raw.path must be a string"]),
    ("store = 1\n", ["'store' must be a table"]),
    ("[params]\ncenter = 3\n", ["params.center must be a table"]),
    ("[executor\nworkers = 2\n", ["not valid TOML", "line 1"]),
    ("[executor]\nworkers = \n", ["not valid TOML", "line 2"]),
])
def test_load_config_errors_are_one_line_naming_file_and_key(tmp_path, text, needles):
    path = _write_toml(tmp_path / "proj", text)
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    msg = str(exc.value)
    assert msg.startswith("pipeline.toml: "), msg
    assert "\n" not in msg, msg
    for needle in needles:
        assert needle in msg, msg


def test_load_config_not_utf8(tmp_path):
    path = tmp_path / "pipeline.toml"
    path.write_bytes(b'[run]\ndag = "\xff"\n')
    with pytest.raises(ConfigError, match=r"^pipeline\.toml: not UTF-8"):
        load_config(path)


def test_load_config_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"pipeline\.toml: file not found"):
        load_config(tmp_path / "pipeline.toml")


# =========================================================================================
# codedigest.py
# =========================================================================================

class Tree:
    """A tiny code tree on disk; every write bumps mtime so the parse cache sees it."""

    def __init__(self, root: Path):
        self.root = root
        self._tick = 1_000_000_000_000_000_000

    def write(self, rel: str, text: str) -> Path:
        path = self.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
        self._tick += 1_000_000_000
        os.utime(path, ns=(self._tick, self._tick))
        return path

    def read(self, rel: str) -> str:
        return (self.root / rel).read_text()

    def digest(self):
        return code_digest("pkgx.a", str(self.root / "pkgx" / "a.py"))


A_SRC = '''\
    """Stage module a."""
    from pkgx import helpers
    from . import rel
    from pipeline import stage
    import pipeline.digest


    def run(x):
        """Run it."""
        return helpers.double(x) + rel.VALUE
'''


@pytest.fixture
def tree(tmp_path) -> Tree:
    t = Tree(tmp_path / "code")
    t.write("pkgx/__init__.py", '"""pkg."""\n')
    t.write("pkgx/a.py", A_SRC)
    t.write("pkgx/helpers.py", '''\
        from pkgx import deep


        def double(x):
            return deep.twice(x)
    ''')
    t.write("pkgx/deep.py", "def twice(x):\n    return 2 * x\n")
    t.write("pkgx/rel.py", "VALUE = 1\n")
    t.write("pkgx/unused.py", "def never():\n    return 0\n")
    # a fake engine package inside the same code root: must never be followed
    t.write("pipeline/__init__.py", "")
    t.write("pipeline/stage.py", "X = 1\n")
    t.write("pipeline/digest.py", "Y = 1\n")
    return t


def test_code_digest_files_map_lists_transitive_modules(tree):
    cd = tree.digest()
    assert set(cd.files) == {"pkgx/__init__.py", "pkgx/a.py", "pkgx/helpers.py", "pkgx/deep.py", "pkgx/rel.py"}
    assert list(cd.files) == sorted(cd.files)
    assert all(len(v) == 64 for v in cd.files.values())
    assert cd.digest == digest_json(cd.files)


def test_code_digest_excludes_engine_package(tree):
    before = tree.digest()
    assert not any(p.startswith("pipeline/") for p in before.files)
    tree.write("pipeline/stage.py", "X = 2  # changed\nZ = 3\n")
    tree.write("pipeline/digest.py", "Y = 99\n")
    assert tree.digest() == before


def test_code_digest_exclude_parameter(tmp_path):
    t = Tree(tmp_path / "code")
    t.write("labstages/__init__.py", "")
    t.write("labstages/a.py", "import zzlib.core\nfrom labstages import b\n")
    t.write("labstages/b.py", "B = 1\n")
    t.write("zzlib/__init__.py", "")
    t.write("zzlib/core.py", "C = 1\n")
    path = str(t.root / "labstages" / "a.py")
    assert set(code_digest("labstages.a", path).files) == {
        "labstages/__init__.py", "labstages/a.py", "labstages/b.py", "zzlib/__init__.py", "zzlib/core.py"}
    excluded = code_digest("labstages.a", path, exclude=("pipeline", "zzlib"))
    assert set(excluded.files) == {"labstages/__init__.py", "labstages/a.py", "labstages/b.py"}
    t.write("zzlib/core.py", "C = 2\n")
    assert code_digest("labstages.a", path, exclude=("pipeline", "zzlib")) == excluded


def test_code_digest_follows_local_package_named_like_an_installed_one(tmp_path, monkeypatch):
    from pipeline import codedigest

    # An installed distribution provides a top-level 'schemas' (motionpipe does, once installed); set
    # here so that the test holds however (or whether) motionpipe is installed.
    monkeypatch.setattr(codedigest, "_distributions", lambda: {"schemas": ["motionpipe"]})
    t, site = Tree(tmp_path / "code"), Tree(tmp_path / "site-packages")
    for tree in (t, site):
        tree.write("labstages/__init__.py", "")
        tree.write("labstages/a.py", "from schemas import motion\n")
        tree.write("schemas/__init__.py", "")
        tree.write("schemas/motion.py", "FPS = 30\n")
    path = str(t.root / "labstages" / "a.py")
    before = code_digest("labstages.a", path)
    assert "schemas/motion.py" in before.files
    t.write("schemas/motion.py", "FPS = 60\n")
    assert code_digest("labstages.a", path).digest != before.digest
    # the control: installed (under site-packages), the other distribution's 'schemas' is not followed
    installed = code_digest("labstages.a", str(site.root / "labstages" / "a.py"))
    assert set(installed.files) == {"labstages/__init__.py", "labstages/a.py"}


def test_code_digest_ignores_comments(tree):
    before = tree.digest()
    src = textwrap.dedent(A_SRC).replace("    return helpers", "    # own-line comment\n    return helpers")
    tree.write("pkgx/a.py", "# leading comment\n" + src.replace("+ rel.VALUE", "+ rel.VALUE  # trailing") + "# end\n")
    tree.write("pkgx/deep.py", "def twice(x):  # doubles\n    # really\n    return 2 * x  # yes\n")
    after = tree.digest()
    assert "# own-line comment" in tree.read("pkgx/a.py")
    assert after == before


def test_code_digest_ignores_docstrings(tree):
    before = tree.digest()
    tree.write("pkgx/a.py", textwrap.dedent(A_SRC).replace('"""Run it."""', '"""Run it, but documented at much greater length."""')
               .replace('"""Stage module a."""', '"""Another module docstring\n\nwith several lines."""'))
    tree.write("pkgx/rel.py", '"""Brand new docstring."""\nVALUE = 1\n')
    tree.write("pkgx/deep.py", 'def twice(x):\n    """New function docstring."""\n    return 2 * x\n')
    assert tree.read("pkgx/a.py") != textwrap.dedent(A_SRC)
    assert tree.digest() == before


def test_code_digest_ignores_blank_lines_and_formatting(tree):
    before = tree.digest()
    tree.write("pkgx/a.py", "\n\n\n" + textwrap.dedent(A_SRC).replace("\n\n\ndef run", "\ndef run")
               .replace("return helpers.double(x) + rel.VALUE", "return (helpers.double(x)\n\n            + rel.VALUE)") + "\n\n\n")
    tree.write("pkgx/deep.py", "\n\ndef twice( x ):\n\n    return 2*x\n\n")
    assert tree.read("pkgx/a.py") != textwrap.dedent(A_SRC)
    assert tree.digest() == before


def test_code_digest_changes_when_helper_body_changes(tree):
    before = tree.digest()
    tree.write("pkgx/deep.py", "def twice(x):\n    return 3 * x\n")
    after = tree.digest()
    assert after.digest != before.digest
    assert changed_files(before.files, after.files) == ["pkgx/deep.py"]


def test_code_digest_changes_when_directly_imported_helper_changes(tree):
    before = tree.digest()
    tree.write("pkgx/helpers.py", "from pkgx import deep\n\n\ndef double(x):\n    return deep.twice(x) + 0\n")
    after = tree.digest()
    assert after.digest != before.digest
    assert changed_files(before.files, after.files) == ["pkgx/helpers.py"]


def test_code_digest_changes_when_relatively_imported_module_changes(tree):
    before = tree.digest()
    tree.write("pkgx/rel.py", "VALUE = 2\n")
    after = tree.digest()
    assert after.digest != before.digest
    assert changed_files(before.files, after.files) == ["pkgx/rel.py"]


def test_code_digest_changes_when_stage_module_changes(tree):
    before = tree.digest()
    tree.write("pkgx/a.py", textwrap.dedent(A_SRC).replace("+ rel.VALUE", "- rel.VALUE"))
    assert tree.digest().digest != before.digest


def test_code_digest_changes_when_parent_package_changes(tree):
    before = tree.digest()
    tree.write("pkgx/__init__.py", "SETTING = 1\n")
    assert tree.digest().digest != before.digest


def test_code_digest_unchanged_when_unimported_module_changes(tree):
    before = tree.digest()
    tree.write("pkgx/unused.py", "def never():\n    return 12345\n\nimport os\n")
    tree.write("other_top.py", "Q = 1\n")
    assert tree.digest() == before


def test_code_digest_new_import_adds_file(tree):
    before = tree.digest()
    tree.write("pkgx/a.py", textwrap.dedent(A_SRC) + "\nfrom .unused import never\n")
    after = tree.digest()
    assert "pkgx/unused.py" in after.files and "pkgx/unused.py" not in before.files
    assert "pkgx/unused.py" in changed_files(before.files, after.files)


def test_code_digest_double_dot_relative_import(tmp_path):
    t = Tree(tmp_path / "code")
    t.write("pkgx/__init__.py", "")
    t.write("pkgx/util.py", "U = 1\n")
    t.write("pkgx/sub/__init__.py", "")
    t.write("pkgx/sub/m.py", "from ..util import U\nfrom .. import other\n")
    t.write("pkgx/other.py", "O = 1\n")
    cd = code_digest("pkgx.sub.m", str(t.root / "pkgx" / "sub" / "m.py"))
    assert set(cd.files) == {"pkgx/__init__.py", "pkgx/util.py", "pkgx/other.py",
                             "pkgx/sub/__init__.py", "pkgx/sub/m.py"}


# =========================================================================================
# cas.py
# =========================================================================================

def test_blobstore_round_trip_and_digest(tmp_path):
    store = BlobStore(tmp_path / "s")
    store.ensure()
    data = b"hello \x00 world"
    digest = store.put(data)
    assert digest == hashlib.sha256(data).hexdigest()
    assert store.exists(digest)
    assert store.get(digest) == data
    assert store.path(digest) == tmp_path / "s" / "cas" / digest[:2] / digest
    assert store.verify(digest) is None
    assert list(store.digests()) == [digest]


def test_blobstore_put_is_idempotent(tmp_path):
    store = BlobStore(tmp_path / "s")
    d1 = store.put(b"abc")
    mtime = store.path(d1).stat().st_mtime_ns
    d2 = store.put(b"abc")
    assert d1 == d2
    assert store.path(d1).stat().st_mtime_ns == mtime
    assert list(store.digests()) == [d1]
    assert store.put(b"abd") != d1
    assert sorted(store.digests()) == sorted([d1, hashlib.sha256(b"abd").hexdigest()])


def test_blobstore_put_leaves_no_temp_file(tmp_path):
    store = BlobStore(tmp_path / "s")
    store.ensure()
    for i in range(5):
        store.put(f"blob {i}".encode())
    assert list(store.tmp.iterdir()) == []


def test_blobstore_verify_detects_flipped_byte(tmp_path):
    store = BlobStore(tmp_path / "s")
    data = bytes(range(256)) * 4
    digest = store.put(data)
    path = store.path(digest)
    corrupted = bytearray(data)
    corrupted[100] ^= 0x01
    os.chmod(path, 0o644)
    path.write_bytes(bytes(corrupted))
    actual = store.verify(digest)
    assert actual == hashlib.sha256(bytes(corrupted)).hexdigest()
    assert actual != digest


def test_blobstore_get_missing(tmp_path):
    store = BlobStore(tmp_path / "s")
    with pytest.raises(FileNotFoundError, match="is missing"):
        store.get("0" * 64)


def test_blobstore_failed_write_leaves_nothing(tmp_path, monkeypatch):
    store = BlobStore(tmp_path / "s")
    store.ensure()
    data = b"will never land"
    digest = hashlib.sha256(data).hexdigest()

    def boom(src, dst):
        raise OSError("disk on fire")

    monkeypatch.setattr(cas_module.os, "replace", boom)
    with pytest.raises(OSError, match="disk on fire"):
        store.put(data)
    assert not store.exists(digest)
    assert not store.path(digest).exists()
    assert list(store.tmp.iterdir()) == []
    monkeypatch.undo()
    assert store.put(data) == digest  # and it works afterwards
    assert store.get(digest) == data


def test_blobstore_failed_fsync_leaves_nothing(tmp_path, monkeypatch):
    store = BlobStore(tmp_path / "s")
    data = b"half written"

    def boom(fd):
        raise KeyboardInterrupt  # a BaseException, as when a run is interrupted

    monkeypatch.setattr(cas_module.os, "fsync", boom)
    with pytest.raises(KeyboardInterrupt):
        store.put(data)
    assert not store.exists(hashlib.sha256(data).hexdigest())
    assert list(store.tmp.iterdir()) == []


def test_blobstore_delete_and_clear_tmp(tmp_path):
    store = BlobStore(tmp_path / "s")
    store.ensure()
    digest = store.put(b"12345")
    assert store.delete(digest) == 5
    assert not store.exists(digest)
    assert store.delete(digest) == 0
    (store.tmp / "leftover.1").write_bytes(b"x")
    assert store.clear_tmp() == 1
    assert list(store.tmp.iterdir()) == []


# =========================================================================================
# lock.py
# =========================================================================================

_HOLDER = textwrap.dedent("""
    import sys, time
    from pipeline.lock import StoreLock
    lock = StoreLock(sys.argv[1])
    lock.acquire("child holder")
    print("locked", flush=True)
    if sys.argv[2] == "release-on-input":
        sys.stdin.readline()
        lock.release()
        print("released", flush=True)
        sys.stdin.readline()
    else:
        time.sleep(120)
""")

_TRIER = textwrap.dedent("""
    import sys
    from pipeline.errors import StoreLockedError
    from pipeline.lock import StoreLock
    try:
        StoreLock(sys.argv[1]).acquire("child trier")
    except StoreLockedError as exc:
        print("LOCKED", exc)
    else:
        print("ACQUIRED")
""")


def _spawn_holder(store: Path, mode: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, str(store), mode], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    line = proc.stdout.readline()
    if line.strip() != "locked":
        proc.kill()
        raise AssertionError(f"holder did not lock: {line!r} {proc.stderr.read()}")
    return proc


def _kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)
    for stream in (proc.stdin, proc.stdout, proc.stderr):
        if stream:
            stream.close()


def test_lock_refused_while_another_process_holds_it_then_free_after_release(tmp_path):
    store = tmp_path / "store"
    child = _spawn_holder(store, "release-on-input")
    try:
        mine = StoreLock(store)
        with pytest.raises(StoreLockedError) as exc:
            mine.acquire("parent")
        msg = str(exc.value)
        assert f"pid {child.pid} " in msg
        assert "child holder" in msg
        assert str(store) in msg
        assert exc.value.exit_code == 3
        assert mine._fd is None

        child.stdin.write("\n")
        child.stdin.flush()
        assert child.stdout.readline().strip() == "released"
        mine.acquire("parent")  # free now
        try:
            assert f"pid {os.getpid()} " in mine.holder()
            assert "'parent'" in mine.holder()
        finally:
            mine.release()
        assert mine.holder() == "another process"  # released lock leaves no holder info
    finally:
        if child.poll() is None:
            child.stdin.write("\n")
            child.stdin.flush()
        _kill(child)


def test_lock_other_process_is_refused_naming_our_pid(tmp_path):
    store = tmp_path / "store"
    lock = StoreLock(store)
    lock.acquire("parent holder")
    try:
        out = subprocess.run([sys.executable, "-c", _TRIER, str(store)], capture_output=True, text=True,
                             cwd=REPO, timeout=60)
        assert out.stdout.startswith("LOCKED"), out.stdout + out.stderr
        assert f"pid {os.getpid()} " in out.stdout
        assert "parent holder" in out.stdout
    finally:
        lock.release()
    out = subprocess.run([sys.executable, "-c", _TRIER, str(store)], capture_output=True, text=True,
                         cwd=REPO, timeout=60)
    assert out.stdout.strip() == "ACQUIRED", out.stdout + out.stderr


def test_lock_released_when_holder_is_sigkilled(tmp_path):
    store = tmp_path / "store"
    child = _spawn_holder(store, "sleep")
    try:
        with pytest.raises(StoreLockedError, match=f"pid {child.pid} "):
            StoreLock(store).acquire("parent")
        os.kill(child.pid, signal.SIGKILL)
        assert child.wait(timeout=30) == -signal.SIGKILL
        lock = StoreLock(store)
        lock.acquire("parent after kill")
        try:
            assert f"pid {os.getpid()} " in lock.holder()
        finally:
            lock.release()
    finally:
        _kill(child)


def test_lock_context_manager_releases(tmp_path):
    store = tmp_path / "store"
    lock = StoreLock(store)
    lock.acquire("ctx")
    with lock:
        pass
    assert lock._fd is None
    out = subprocess.run([sys.executable, "-c", _TRIER, str(store)], capture_output=True, text=True,
                         cwd=REPO, timeout=60)
    assert out.stdout.strip() == "ACQUIRED", out.stdout + out.stderr


# =========================================================================================
# stage.py: declaration errors
# =========================================================================================

def _func(*params: str):
    def func(**kwargs):
        return None

    func.__signature__ = inspect.Signature(
        [inspect.Parameter(p, inspect.Parameter.POSITIONAL_OR_KEYWORD) for p in params])
    return func


@dataclasses.dataclass
class SomeParams:
    k: int = 1


def _group_by(clips, params):
    return {"all": list(clips)}


def test_stage_valid_declaration():
    st_ = stage(name="center", version="1", inputs={"joints": "raw", "stats": Input("stats", broadcast=True)},
                output=ANY_JSON, params=SomeParams)(_func("joints", "stats", "params", "clip_id"))
    assert st_.inputs["joints"] == Input("raw")
    assert st_.wants == frozenset({"params", "clip_id"})
    assert st_.primary_port() == "joints"
    assert st_.default_params() == SomeParams()


@pytest.mark.parametrize("kwargs, func, expected", [
    (dict(name="Center"), _func("x"), r"stage 'Center' .*name must match"),
    (dict(name="1abc"), _func("x"), r"name must match"),
    (dict(name="has-dash"), _func("x"), r"name must match"),
    (dict(version=""), _func("x"), r"version must be a non-empty string"),
    (dict(version=1), _func("x"), r"version must be a non-empty string"),
    (dict(granularity="batch"), _func("x"), r"granularity must be one of clip, global, group"),
    (dict(granularity="global", expand=True), _func("x"), r"expand=True needs granularity 'clip'"),
    (dict(granularity="group"), _func("x"), r"group_by is required for, and only for"),
    (dict(group_by=_group_by), _func("x"), r"group_by is required for, and only for"),
    (dict(params=dict), _func("x", "params"), r"params must be a dataclass"),
    (dict(inputs={}), _func(), r"needs at least one input"),
    (dict(granularity="global", inputs={"x": Input("raw", broadcast=True)}), _func("x"),
     r"broadcast/optional ports are for clip stages"),
    (dict(granularity="group", group_by=_group_by, inputs={"x": Input("raw", optional=True)}), _func("x"),
     r"broadcast/optional ports are for clip stages"),
    (dict(inputs={"g": Input("g", broadcast=True)}), _func("g"), r"a clip stage needs one non-broadcast input"),
    (dict(inputs={"x": "raw", "y": "raw"}), _func("x"), r"function has no parameter for port\(s\) y"),
    (dict(params=SomeParams), _func("x"), r"declares params but the function takes no 'params' argument"),
])
def test_stage_declaration_errors(kwargs, func, expected):
    args = dict(name="center", version="1", inputs={"x": "raw"}, output=ANY_JSON)
    args.update(kwargs)
    with pytest.raises(DagError, match=expected) as exc:
        stage(**args)(func)
    assert f"stage {args['name']!r}" in str(exc.value)


def test_stage_params_instance_is_refused():
    with pytest.raises(DagError, match=r"params must be a dataclass"):
        stage(name="center", version="1", inputs={"x": "raw"}, output=ANY_JSON,
              params=SomeParams())(_func("x", "params"))


# =========================================================================================
# dag.py: wiring errors
# =========================================================================================

def _st(name, inputs, granularity="clip"):
    group_by = _group_by if granularity == "group" else None
    return stage(name=name, version="1", inputs=inputs, output=ANY_JSON, granularity=granularity,
                 group_by=group_by)(_func(*inputs))


RAW = Source("raw", pattern="*.npy")


def test_dag_valid_is_topologically_sorted():
    stats = _st("stats", {"x": "center"}, granularity="global")
    norm = _st("norm", {"x": "center", "stats": Input("stats", broadcast=True)})
    center = _st("center", {"x": "raw"})
    dag = Dag("demo", sources=[RAW], stages=[norm, stats, center])
    order = [s.name for s in dag.stages]
    assert order.index("center") < order.index("stats") < order.index("norm")
    assert [s.name for s in dag.upstream(["stats"])] == ["center", "stats"]
    assert {s.name for s in dag.consumers("center")} == {"stats", "norm"}


def test_dag_unknown_input():
    with pytest.raises(DagError, match=r"dag 'd': stage 'a' input 'x': no source or stage named 'nope'"):
        Dag("d", sources=[RAW], stages=[_st("a", {"x": "nope"})])


def test_dag_cycle():
    a = _st("a", {"x": "b"})
    b = _st("b", {"y": "a"})
    with pytest.raises(DagError, match=r"dag 'd': cycle a -> b -> a"):
        Dag("d", sources=[RAW], stages=[a, b])


def test_dag_self_cycle():
    with pytest.raises(DagError, match=r"cycle a -> a"):
        Dag("d", sources=[RAW], stages=[_st("a", {"x": "a"})])


def test_dag_longer_cycle_behind_valid_stage():
    stages = [_st("a", {"x": "raw"}), _st("b", {"x": "a", "y": "d"}), _st("c", {"x": "b"}), _st("d", {"x": "c"})]
    with pytest.raises(DagError, match=r"^dag 'd': cycle b -> d -> c -> b$"):
        Dag("d", sources=[RAW], stages=stages)


def test_dag_duplicate_stage_name():
    with pytest.raises(DagError, match=r"dag 'd': name 'a' is used twice"):
        Dag("d", sources=[RAW], stages=[_st("a", {"x": "raw"}), _st("a", {"y": "raw"})])


def test_dag_stage_name_clashes_with_source():
    with pytest.raises(DagError, match=r"name 'raw' is used twice"):
        Dag("d", sources=[RAW], stages=[_st("raw", {"x": "raw"})])


def test_dag_broadcast_of_non_global_stage():
    c = _st("c", {"x": "raw"})
    d = _st("d", {"x": "raw", "c": Input("c", broadcast=True)})
    with pytest.raises(DagError, match=r"stage 'd' input 'c': broadcast needs a global stage, 'c' is clip"):
        Dag("d", sources=[RAW], stages=[c, d])


def test_dag_global_consumed_without_broadcast():
    g = _st("g", {"x": "raw"}, granularity="global")
    d = _st("d", {"x": "raw", "g": "g"})
    with pytest.raises(DagError, match=r"stage 'd' input 'g': 'g' is global; declare the port with broadcast=True"):
        Dag("d", sources=[RAW], stages=[g, d])


def test_dag_global_stage_reads_a_global_stage_as_a_one_entry_mapping():
    g = _st("g", {"x": "raw"}, granularity="global")
    h = _st("h", {"g": "g"}, granularity="global")
    assert [st.name for st in Dag("d", sources=[RAW], stages=[h, g]).stages] == ["g", "h"]


def test_dag_source_cannot_be_broadcast():
    d = _st("d", {"x": "raw", "y": Input("raw", broadcast=True)})
    with pytest.raises(DagError, match=r"stage 'd' input 'y': a source cannot be broadcast"):
        Dag("d", sources=[RAW], stages=[d])


def test_dag_upstream_unknown_stage_is_config_error():
    dag = Dag("d", sources=[RAW], stages=[_st("a", {"x": "raw"})])
    with pytest.raises(ConfigError, match=r"dag 'd' has no stage 'zz'"):
        dag.upstream(["zz"])


@dataclasses.dataclass(frozen=True)
class TableParams:
    folders: dict[str, str] = dataclasses.field(default_factory=dict)


def test_bind_params_table_is_a_dict_sorted_by_key():
    p = bind_params(TableParams, {"folders": {"b": "B", "a": "A"}}, "params.x")
    assert p.folders == {"a": "A", "b": "B"} and list(p.folders) == ["a", "b"]
    assert params_to_json(p) == {"folders": {"a": "A", "b": "B"}}


@pytest.mark.parametrize("value, expected", [
    ([1], r"params\.x\.folders must be a table, got list"),
    ({"a": 1}, r"params\.x\.folders\.a must be a string, got int"),
])
def test_bind_params_table_errors_name_the_key(value, expected):
    with pytest.raises(ConfigError, match=expected):
        bind_params(TableParams, {"folders": value}, "params.x")


def test_source_pattern_braces_and_folder_crossing_star():
    from pipeline.errors import SourceError
    from pipeline.source_files import expand_braces, pattern_matcher

    assert expand_braces("{a,b}/x{1,2}.txt") == ["a/x1.txt", "a/x2.txt", "b/x1.txt", "b/x2.txt"]
    match = pattern_matcher("{train,val,train_val}.txt")
    assert match("train.txt") and match("train_val.txt") and not match("texts/train.txt")
    assert not match("test.txt")
    assert pattern_matcher("*.txt")("texts/000000.txt")  # "*" crosses folders
    with pytest.raises(SourceError, match="unbalanced"):
        expand_braces("{a,b.txt")


def test_codec_keeps_zero_dimensional_arrays():
    value = np.asarray(120.0)
    back = decode(encode(value)[0])
    assert back.shape == () and back == 120.0
    record = decode(encode({"fps": value, "meta": {"a": 1}})[0])
    assert record["fps"].shape == ()
