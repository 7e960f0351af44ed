"""Stage families (pipeline/family.py): one function declared once, instantiated by name, inputs
and bindings; workers rebuild an instance from its family, keys and code digests follow it."""

import pickle
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from pipeline import Input, family
from pipeline.errors import DagError
from pipeline.keys import stage_code_digest, static_key
from pipeline.schema import Array, Schema

REPO = Path(__file__).resolve().parents[1]
TOY_CODE = Path(__file__).parent / "toyproject" / "code"
VEC = Schema(name="vec", version="1", body=Array("float64", (None,)))


@dataclass(frozen=True)
class Gain:
    factor: float = 1.0


@family(version="2", params=Gain, output=VEC)
def gained(params, *, offset, **ports):
    return sum(np.asarray(v) for v in ports.values()) * params.factor + offset


@family(version=lambda tag: f"v-{tag}", inputs=lambda tag: {"x": Input(f"{tag}_in")},
        output=lambda tag: Schema(name=f"{tag}_out", version="1", body=Array("float64", (None,))))
def tagged(x, *, tag):
    return x


def test_an_instance_is_a_stage_with_its_name_inputs_and_bindings():
    st = gained.instance("gain_ab", inputs={"a": "a_stage", "b": "b_stage"}, offset=3.0)
    assert (st.name, st.version, st.params, st.output) == ("gain_ab", "2", Gain, VEC)
    assert {p: i.ref for p, i in st.inputs.items()} == {"a": "a_stage", "b": "b_stage"}
    assert st.wants == frozenset({"params"})
    out = st(a=np.ones(2), b=np.ones(2), params=Gain(2.0))  # the bindings are passed by the stage itself
    assert out.tolist() == [7.0, 7.0]
    assert gained.func(params=Gain(), offset=1.0, a=np.zeros(1)).tolist() == [1.0]


def test_version_inputs_and_output_may_follow_the_bindings():
    st = tagged.instance("tagged_walk", tag="walk")
    assert st.version == "v-walk" and st.inputs["x"].ref == "walk_in" and st.output.name == "walk_out"


def test_a_pickled_instance_is_rebuilt_from_its_family_not_found_as_a_module_attribute():
    st = gained.instance("nowhere_bound", inputs={"a": Input("up", optional=True)}, params=Gain, offset=1.5)
    assert not any("nowhere_bound" in getattr(m, "__dict__", {}) for m in list(sys.modules.values()))
    again = pickle.loads(pickle.dumps(st))
    assert again is not st and again.family is gained
    assert (again.name, dict(again.bound), dict(again.inputs), again.params) == \
        (st.name, {"offset": 1.5}, {"a": Input("up", optional=True)}, Gain)


@dataclass(frozen=True)
class OtherGain:
    factor: float = 3.0


def test_an_instance_with_its_own_params_class_keeps_it_through_pickling():
    st = gained.instance("gain_other", inputs={"a": "x"}, params=OtherGain, offset=0.0)
    assert st.params is OtherGain and pickle.loads(pickle.dumps(st)).params is OtherGain


@pytest.mark.parametrize("kwargs, message", [
    (dict(inputs={"a": "x"}), r"binding\(s\) offset missing"),
    (dict(inputs={"a": "x"}, offset=1.0, scale=2.0), r"scale is not a keyword-only parameter"),
    (dict(offset=1.0), r"the family declares no inputs; give inputs="),
])
def test_instance_errors_name_the_stage_and_the_family(kwargs, message):
    with pytest.raises(DagError, match=r"stage 'bad' \(family test_families:gained\): " + message):
        gained.instance("bad", **kwargs)


def test_a_bindings_value_is_in_the_static_key_and_equal_bindings_give_equal_keys():
    def key(offset):
        st = gained.instance("g", inputs={"a": "x"}, offset=offset)
        return static_key(st, Gain(), {}, "env").digest

    assert key(1.0) == key(1.0)
    assert key(1.0) != key(2.0)


def test_an_instance_digest_covers_a_bound_functions_module():
    sys.path.insert(0, str(TOY_CODE))
    try:
        from toystages.family import Rule, weighted

        files = stage_code_digest(weighted.instance("w", inputs={"a": "parse"}, rule=Rule(1.0))).files
    finally:
        sys.path.remove(str(TOY_CODE))
    assert {"toystages/family.py", "toystages/helpers.py"} <= set(files)  # Rule.apply lives in helpers
    assert "toydags.py" not in files


@pytest.mark.parametrize("executor", ["serial", "process"])
def test_two_instances_of_one_family_run_in_workers_and_rerun_alone_when_their_binding_changes(make_toy, executor):
    toy = make_toy(f"ws-{executor}", n_clips=3)
    toy.run("--dag", "toydags:family_dag", "--executor", executor)
    first = toy.outputs()
    assert {s for s, _ in first} >= {"doubled", "mixed"}
    doubled = toy.db().execute(
        "select count(*) from actions where stage = 'doubled'").fetchone()[0]
    assert doubled == 3
    toy.edit("code/toydags.py", 'rule=Rule(0.5)', 'rule=Rule(0.25)')
    toy.run("--dag", "toydags:family_dag", "--executor", executor)
    assert {s for s, _ in toy.executed()} == {"mixed"}
    after = toy.outputs()
    assert all(first[k] == v for k, v in after.items() if k[0] != "mixed")
    assert all(first[k] != v for k, v in after.items() if k[0] == "mixed")


def test_no_stage_module_assigns_a_signature_or_builds_closures_for_the_engine():
    for path in sorted((REPO / "stages").rglob("*.py")) + sorted((REPO / "dags").rglob("*.py")):
        text = path.read_text()
        assert "__signature__" not in text, path
        assert "stages.declare" not in text and "bind(globals()" not in text, path
    assert not (REPO / "stages" / "declare.py").exists()
