"""Paths from data files and scanned files stay inside their source root."""

from __future__ import annotations

import os

import pytest

from stages.readers.paths import PathEscapeError, inside_root, normalise_relative


@pytest.mark.parametrize("path, clean", [("./pose_data/KIT/3/a.npy", "pose_data/KIT/3/a.npy"),
                                         ("CMU//CMU/01/x.npz", "CMU/CMU/01/x.npz"),
                                         ("a/./b", "a/b")])
def test_normalise_relative_cleans(path, clean):
    assert normalise_relative(path, "f") == clean


@pytest.mark.parametrize("path, why", [("../x", "climbs"), ("a/../../x", "climbs"), ("/etc/passwd", "absolute"),
                                       ("C:/x", "absolute"), ("a\\b", "absolute"), ("", "empty"),
                                       ("a\x00b", "NUL"), ("./", "root itself")])
def test_normalise_relative_refuses(path, why):
    with pytest.raises(PathEscapeError, match=why) as err:
        normalise_relative(path, "index.csv line 3")
    assert str(err.value).startswith("index.csv line 3: ")


def test_inside_root_follows_symlinks(tmp_path):
    root = tmp_path / "root"
    (root / "a").mkdir(parents=True)
    (root / "a" / "in.npz").write_bytes(b"x")
    outside = tmp_path / "secret.npz"
    outside.write_bytes(b"y")
    os.symlink(outside, root / "a" / "out.npz")
    os.symlink(root / "a" / "in.npz", root / "a" / "alias.npz")
    assert inside_root(str(root / "a" / "in.npz"), "a/in.npz")
    assert inside_root(str(root / "a" / "alias.npz"), "a/alias.npz")
    assert not inside_root(str(root / "a" / "out.npz"), "a/out.npz")
    assert not inside_root(str(root / "a" / "in.npz"), "b/in.npz")  # rel does not match the path
