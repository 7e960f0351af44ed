"""Fuzzing ``h36m.parse_expmap_text``: mutated valid files give the reader's own H36MFormatError
(with the right line and reason) or exactly the array the text holds; never another exception.

The oracle for mixed mutations is an independent model of the format written from its
description: ASCII, LF or CRLF line ends, trailing blank lines ignored, 99 comma-separated
decimal numbers per line (optional sign, digits with an optional point, optional exponent;
surrounding spaces, tabs, VT, FF, CR allowed, as Python's float() strips them), all finite."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stages.readers.h36m import H36MFormatError, parse_expmap_text
from stages.synth.h36m_writer import expmap_text

NAME = "S7/phoning_2.txt"
COLS = 99
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

_WS = " \t\n\x0b\x0c\r"  # the ASCII whitespace float() strips (str.strip() also strips \x1c-\x1f)
_DECIMAL = re.compile(rf"[{_WS}]*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?[{_WS}]*")


def model(data: bytes) -> np.ndarray | None:
    """The rows the format says ``data`` holds, or None where it is malformed."""
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        return None
    lines = text.split("\n")
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        return None
    rows = []
    for line in lines:
        fields = (line[:-1] if line.endswith("\r") else line).split(",")
        if len(fields) != COLS or not all(_DECIMAL.fullmatch(f) for f in fields):
            return None
        values = [float(f) for f in fields]
        if not np.isfinite(values).all():
            return None
        rows.append(values)
    return np.array(rows)


def _rows(seed: int, n: int) -> np.ndarray:
    """Values on the 1e-7 grid (exact through %.7f), some columns -0.0 as in the real files."""
    rng = np.random.default_rng(seed)
    rows = rng.integers(-2 * 10**8, 2 * 10**8, size=(n, COLS)) / 1e7
    rows[:, rng.choice(COLS, 10, replace=False)] = -0.0
    return rows


def _fields(rows: np.ndarray) -> list[list[str]]:
    return [line.split(",") for line in expmap_text(rows).decode("ascii").splitlines()]


@st.composite
def valid_file(draw):
    rows = _rows(draw(st.integers(0, 2**32 - 1)), draw(st.integers(1, 5)))
    return rows, _fields(rows)


@st.composite
def layout(draw, n_lines: int) -> dict:
    """Value-preserving choices: line ends, spaces around fields, trailing blank lines, final LF."""
    return {"crlf": draw(st.lists(st.booleans(), min_size=n_lines, max_size=n_lines)),
            "pad": draw(st.lists(st.tuples(st.integers(0, n_lines - 1), st.integers(0, COLS - 1),
                                           st.sampled_from([" ", "  ", "\t", " \t"]), st.booleans()), max_size=4)),
            "tail": draw(st.sampled_from(["", "\n", "\n\n", "\r\n", "\n  \n", " \n"])),
            "final_newline": draw(st.booleans())}


def render(fields: list[list[str]], lay: dict) -> bytes:
    fields = [list(f) for f in fields]
    for line, col, pad, after in lay["pad"]:
        if line < len(fields) and col < len(fields[line]):
            fields[line][col] = fields[line][col] + pad if after else pad + fields[line][col]
    ends = ["\r\n" if crlf else "\n" for crlf in lay["crlf"]]
    text = "".join(",".join(f) + ends[i % len(ends)] for i, f in enumerate(fields))
    if not lay["final_newline"] and text.endswith("\n"):
        text = text[: -2 if text.endswith("\r\n") else -1]
        return text.encode("utf-8")
    return (text + lay["tail"]).encode("utf-8")


def _same(out: np.ndarray, rows: np.ndarray) -> None:
    assert out.shape == rows.shape and out.dtype == np.float64
    np.testing.assert_array_equal(out, rows)
    np.testing.assert_array_equal(np.signbit(out), np.signbit(rows))  # -0.0 stays -0.0


# --- value-preserving mutations: the exact rows come back ---------------------------------------

@FUZZ
@given(valid_file(), st.data())
def test_preserving_mutations_parse_exactly(file, data):
    rows, fields = file
    out = parse_expmap_text(render(fields, data.draw(layout(len(fields)))), NAME)
    _same(out, rows)


# --- one breaking mutation: H36MFormatError naming file, line and reason ------------------------

_NOT_NUMBERS = ["abc", "", " ", "1.2.3", "--1", "+-1", "1e", "e5", ".", "0x10", "1_0", "1_000.5", "\x00", "1 2",
                "0.5.", "1e5.0", "#"]
_NON_FINITE = ["nan", "NaN", "-nan", "inf", "-inf", "+Infinity", "1e400", "-1e999"]


@st.composite
def broken_file(draw):
    rows, fields = draw(valid_file())
    n = len(fields)
    line = draw(st.integers(0, n - 1))
    col = draw(st.integers(0, COLS - 1))
    kind = draw(st.sampled_from(["extra", "missing", "not_a_number", "non_finite", "blank", "non_ascii", "empty"]))
    if kind == "extra":
        fields[line].insert(col, "0.5")
        reason = "got 100 columns"
    elif kind == "missing":
        del fields[line][col]
        reason = "got 98 columns"
    elif kind == "not_a_number":
        fields[line][col] = draw(st.sampled_from(_NOT_NUMBERS))
        reason = f"column {col}: not a number"
    elif kind == "non_finite":
        fields[line][col] = draw(st.sampled_from(_NON_FINITE))
        reason = f"column {col}: non-finite"
    elif kind == "blank":
        line = draw(st.integers(1, n)) if n > 1 else 1
        if line == n:  # a blank line at the end is allowed; put it inside instead
            fields.append(list(fields[0]))
        fields.insert(line, [""])
        reason = "got blank line"
    elif kind == "non_ascii":
        fields[line][col] = fields[line][col][:1] + draw(st.sampled_from(["\xe9", "\u2212", "\xa0", "\U0001f600"])) \
            + fields[line][col][1:]
        reason = "non-ASCII byte"
    else:
        fields, line = [], 0
        reason = "empty file"
    lay = draw(layout(max(len(fields), 1)))
    return render(fields, lay) if fields else lay["tail"].encode("ascii"), line + 1, reason


@FUZZ
@given(broken_file())
def test_breaking_mutation_raises_format_error(case):
    data, line, reason = case
    with pytest.raises(H36MFormatError) as info:
        parse_expmap_text(data, NAME)
    msg = str(info.value)
    assert msg.startswith(f"{NAME}: line {line}: ") and reason in msg, (msg, line, reason)
    assert model(data) is None


# --- anything: agrees with the model ------------------------------------------------------------

def check_against_model(data: bytes) -> None:
    expected = model(data)
    try:
        out = parse_expmap_text(data, NAME)
    except H36MFormatError as exc:
        assert str(exc).startswith(f"{NAME}: line "), str(exc)
        assert expected is None, f"rejected a valid file: {exc}"
    else:
        assert expected is not None, "accepted a malformed file"
        _same(out, expected)


@st.composite
def damaged_file(draw) -> bytes:
    """A valid file cut, spliced or sprinkled with bytes: may or may not stay valid."""
    rows, fields = draw(valid_file())
    data = bytearray(render(fields, draw(layout(len(fields)))))
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["cut", "drop", "insert", "replace", "dup_line"]))
        at = draw(st.integers(0, len(data)))
        if op == "cut":
            del data[at:]
        elif op == "drop":
            del data[at: at + draw(st.integers(1, 12))]
        elif op in ("insert", "replace"):
            piece = draw(st.sampled_from([b",", b"\n", b"\r\n", b"\r", b" ", b"-", b"e", b".", b"9", b"0", b"_",
                                          b"nan", b"\xff", b"\xc3\xa9", b"\x00", b"\x1f", b"1,2", b",0.5"]))
            data[at: at + (len(piece) if op == "replace" else 0)] = piece
        else:
            lines = bytes(data).split(b"\n")
            k = draw(st.integers(0, len(lines) - 1))
            data[:] = b"\n".join(lines[: k + 1] + lines[k:])
        if not data:
            break
    return bytes(data)


@FUZZ
@given(damaged_file())
def test_damaged_file_matches_model(data):
    check_against_model(data)


_PIECES = st.sampled_from(["0.5", "-1e3", "", " ", ",", "\n", "\r\n", "\r", "nan", "inf", "x", "1_0", "\x00", "\xe9",
                           "1e400", "+.5", "-0.0000000", ",".join(["0.25"] * COLS), ",".join(["0.25"] * COLS) + "\n"])


@FUZZ
@given(st.one_of(st.binary(max_size=600), st.lists(_PIECES, max_size=12).map(lambda xs: "".join(xs).encode("utf-8"))))
def test_arbitrary_bytes_match_model(data):
    check_against_model(data)


# --- the bugs the fuzzing found, pinned ---------------------------------------------------------

@pytest.mark.parametrize("token", ["1_0", "1_000.5", "0.000_1", "1e1_0"])
def test_underscore_digit_groups_are_not_numbers(token):
    """float() reads "1_0" as 10.0; the format has no digit separators (found by the fuzz)."""
    row = ["0.5"] * COLS
    row[7] = token
    data = (",".join(["0.5"] * COLS) + "\n" + ",".join(row) + "\n").encode()
    with pytest.raises(H36MFormatError, match=f"^{NAME}: line 2: column 7: not a number"):
        parse_expmap_text(data, NAME)
