"""An expand stage may yield its children one at a time: each is validated, encoded and stored
before the next is made, with the same bytes and digests as returning a dict."""

from __future__ import annotations

import gc
import weakref

import numpy as np
import pytest

from pipeline import Array, Input, Schema, notice, stage
from pipeline.cas import BlobStore
from pipeline.worker import Item, run_item

VECTOR = Schema(name="gen_vector", version="1", body=Array("float64", (None,)))
alive: list[weakref.ref] = []  # the children a generator made and that are still in memory
peak_alive: list[int] = []


class Child(np.ndarray):
    """A float64 vector that can be weakly referenced (to count the children held at once)."""


def _child(i: int) -> np.ndarray:
    value = np.full(1000, float(i)).view(Child)
    gc.collect()
    peak_alive.append(sum(r() is not None for r in alive))
    alive.append(weakref.ref(value))
    return value


@stage(name="gen_split", version="1", inputs={"raw": Input("raw")}, output=VECTOR, expand=True)
def gen_split(raw):
    notice("made lazily")
    return ((f"c{i:02d}", _child(i)) for i in reversed(range(20)))


@stage(name="dict_split", version="1", inputs={"raw": Input("raw")}, output=VECTOR, expand=True)
def dict_split(raw):
    return {f"c{i:02d}": np.full(1000, float(i)) for i in range(20)}


@stage(name="bad_split", version="1", inputs={"raw": Input("raw")}, output=VECTOR, expand=True)
def bad_split(raw):
    yield "c00", np.zeros(3)
    yield "c00", np.ones(3)


def _run(st, tmp_path):
    store = BlobStore(tmp_path / "store")
    store.ensure()
    return run_item(st, None, store, Item("u", "k", {"raw": ("none",)}))


def test_generator_children_are_stored_one_at_a_time_with_dict_bytes(tmp_path):
    alive.clear()
    peak_alive.clear()
    lazy, eager = _run(gen_split, tmp_path), _run(dict_split, tmp_path)
    assert lazy.ok and eager.ok, (lazy.message, eager.message)
    assert [o[0] for o in lazy.outputs] == [f"c{i:02d}" for i in range(20)]  # sorted, as for a dict
    assert [o[1] for o in lazy.outputs] == [o[1] for o in eager.outputs]
    assert lazy.notices == ["made lazily"]
    assert max(peak_alive) <= 2  # never more than the child being stored and the one being made


def test_a_generator_that_repeats_a_child_fails_the_unit(tmp_path):
    res = _run(bad_split, tmp_path)
    assert not res.ok and "yielded child clip 'c00' twice" in res.message


@pytest.mark.parametrize("value", ["text", 3])
def test_an_expand_result_that_is_not_pairs_is_refused(tmp_path, value):
    @stage(name="odd_split", version="1", inputs={"raw": Input("raw")}, output=VECTOR, expand=True)
    def odd_split(raw):
        return value

    res = _run(odd_split, tmp_path)
    assert not res.ok and res.error_type == "TypeError" and "(child, value) pairs" in res.message
