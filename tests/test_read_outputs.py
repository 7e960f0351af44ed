"""Workspace.read_outputs: a stage's current outputs, decoded lazily, in clip order."""

from __future__ import annotations

import numpy as np

from pipeline.workspace import Workspace


def test_read_outputs_decodes_current_outputs_in_clip_order(toy):
    toy.cli("run")
    outputs = Workspace.open(toy.root).read_outputs("parse")
    assert list(outputs) == [f"c{i}" for i in range(6)] and len(outputs) == 6
    np.testing.assert_array_equal(outputs["c2"], [2.0, 3.0, 4.0, 5.0])
    toy.write_clip("c2", "9 9")
    toy.cli("run")
    np.testing.assert_array_equal(Workspace.open(toy.root).read_outputs("parse")["c2"], [9.0, 9.0])
    assert len(Workspace.open(toy.root).read_outputs("no_such_stage")) == 0
