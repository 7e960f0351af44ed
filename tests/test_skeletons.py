"""Reference skeletons, joint mappings and forward kinematics (schemas/skeletons.py, kinematics.py).

Expected numbers are quoted from ../shared/docs/sources.md §5.1 and §6, models_dsag_umcvae.md §1.1
and humanml3d_t2mgpt.md §1.1; the real-data checks use ../shared/samples and ../shared/oracle and
are skipped when those folders are absent.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from stages.geometry.kinematics import (
    bone_lengths,
    forward_kinematics,
    offsets_from_joints,
    topological_order,
)
from schemas.skeletons import (
    MAPPINGS,
    SKELETONS,
    JointMapping,
    Skeleton,
    get_mapping,
    get_skeleton,
    joint_side,
    mirror_name,
    parents_from_chains,
)

SHARED = Path(__file__).resolve().parent.parent.parent / "shared"
TREES = sorted(k for k, s in SKELETONS.items() if s.has_tree)


def random_rotations(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Uniform random rotation matrices (shape + (3, 3)) via QR with a sign fix."""
    q, r = np.linalg.qr(rng.normal(size=shape + (3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=-2, axis2=-1))[..., None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1
    return q


def rodrigues(axis_angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of axis-angle vectors (..., 3)."""
    theta = np.linalg.norm(axis_angle, axis=-1)[..., None, None]
    a = axis_angle / np.maximum(theta[..., 0], np.finfo(float).eps)
    k = np.zeros(axis_angle.shape + (3,))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -a[..., 2], a[..., 1], -a[..., 0]
    k = k - np.swapaxes(k, -1, -2)
    return np.eye(3) + np.sin(theta) * k + (1 - np.cos(theta)) * (k @ k)


def path_to_root(parents, j):
    path = [j]
    while parents[path[-1]] >= 0:
        path.append(parents[path[-1]])
    return path


# --- registry and documented numbers -------------------------------------------------------------

COUNTS = {"smpl24": 24, "smplh52": 52, "smplx55": 55, "dsag52": 52, "ntu25": 25, "h36m32": 32,
          "h36m17": 17, "h36m_ltd22": 22, "spin49": 49, "a2m18": 18, "t2m22": 22}


def test_registry_holds_the_documented_skeletons():
    assert {k: s.num_joints for k, s in SKELETONS.items()} == COUNTS
    for key, skeleton in SKELETONS.items():
        assert skeleton.id == key
        assert len(skeleton.mirror) == skeleton.num_joints
        if skeleton.has_tree:
            assert len(skeleton.parents) == skeleton.num_joints
            assert sorted(topological_order(skeleton.parents)) == list(range(skeleton.num_joints))


@pytest.mark.parametrize("key", sorted(SKELETONS))
def test_every_skeleton_revalidates(key):
    skeleton = SKELETONS[key]
    assert Skeleton(**dataclasses.asdict(skeleton)) == skeleton


@pytest.mark.parametrize("key", [k for k in TREES if k != "ntu25"])
def test_parents_precede_children(key):
    # All documented trees except Kinect's list parents before children.
    assert all(p < j for j, p in enumerate(SKELETONS[key].parents))


def test_get_skeleton_unknown_lists_ids():
    assert get_skeleton("smpl24") is SKELETONS["smpl24"]
    with pytest.raises(KeyError, match="known: .*h36m32.*t2m22"):
        get_skeleton("smpl")


def test_smpl_family_spot_checks():
    smpl, smplh, smplx, dsag = (SKELETONS[k] for k in ("smpl24", "smplh52", "smplx55", "dsag52"))
    assert smpl.parents == (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19,
                            20, 21)
    assert smpl.names[9] == "spine3" and smpl.names[15] == "head" and smpl.names[23] == "right_hand"
    assert smpl.chains[3] == (9, 13, 16, 18, 20, 22)
    for s in (smplh, smplx, dsag):
        assert s.names[:22] == smpl.names[:22] and s.parents[:22] == smpl.parents[:22]
    assert smplh.names[22:25] == ("left_index1", "left_index2", "left_index3")
    assert smplh.names[28] == "left_pinky1" and smplh.names[36] == "left_thumb3"
    assert smplh.names[37] == "right_index1" and smplh.names[51] == "right_thumb3"
    assert smplh.parents[22:26] == (20, 22, 23, 20) and smplh.parents[37:41] == (21, 37, 38, 21)
    assert smplh.parents[49:] == (21, 49, 50)
    assert smplx.names[22:25] == ("jaw", "left_eye_smplhf", "right_eye_smplhf")
    assert smplx.parents[22:26] == (15, 15, 15, 20) and smplx.parents[40] == 21
    assert smplx.parents[52:] == (21, 52, 53)
    # DSAG: the SMPL-X reduction has exactly the SMPL-H tree (models_dsag_umcvae.md §1.1).
    assert dsag.names == smplh.names and dsag.parents == smplh.parents


def test_ntu_spot_checks():
    ntu = SKELETONS["ntu25"]
    assert ntu.names[0] == "SpineBase" and ntu.names[20] == "SpineShoulder"
    assert ntu.names[7] == "HandLeft" and ntu.names[24] == "ThumbRight"
    assert ntu.parents == (-1, 0, 20, 2, 20, 4, 5, 6, 20, 8, 9, 10, 0, 12, 13, 14, 0, 16, 17, 18, 1,
                           7, 7, 11, 11)
    # ST-GCN "inward" list (1-based) equals the tree except for the 0-1 link.
    inward = [2, 1, 21, 3, 21, 5, 6, 7, 21, 9, 10, 11, 1, 13, 14, 15, 1, 17, 18, 19, 2, 8, 8, 12, 12]
    differ = [j for j, p in enumerate(ntu.parents) if p != inward[j] - 1]
    assert differ == [0]
    assert ntu.up_axis == "y" and ntu.units == "m"


def test_h36m_spot_checks():
    h36m, h17 = SKELETONS["h36m32"], SKELETONS["h36m17"]
    assert h36m.names[:4] == ("Hips", "RightUpLeg", "RightLeg", "RightFoot")
    assert h36m.names[8] == "LeftFoot"  # not "right ankle" (jutanke/mocap#8 typo)
    assert h36m.names[22] == "L_Wrist_End" and h36m.names[28] == "RightHandThumb"
    assert [h36m.names[j] for j in (5, 10, 15, 21, 23, 29, 31)] == [
        "RightToeBase_Site", "LeftToeBase_Site", "Head_Site", "LeftHandThumb_Site",
        "L_Wrist_End_Site", "RightHandThumb_Site", "R_Wrist_End_Site"]
    assert h36m.parents[16] == 12 and h36m.parents[22] == 19 and h36m.parents[30] == 27
    offsets = h36m.offsets_array()
    assert offsets.shape == (32, 3) and h36m.units == "mm"
    np.testing.assert_array_equal(offsets[1], [-132.948591, 0, 0])
    np.testing.assert_array_equal(offsets[26], [0, 278.892924, 0])
    np.testing.assert_array_equal(offsets[30], [0, 137.499922, 0])
    # Transcription check: mirrored bones agree to 0.02 mm, except the wrist ends (100 vs 137.5).
    length = np.linalg.norm(offsets, axis=-1)
    mirrored = length[list(h36m.mirror)]
    asymmetric = [j for j in range(32) if abs(length[j] - mirrored[j]) > 0.02]
    assert asymmetric == [22, 30]
    assert h17.parents == (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15)
    assert h17.names[8] == "Thorax" and h17.names[9] == "Neck/Nose" and h17.names[16] == "RWrist"


def test_h36m17_parents_follow_the_subset_rule():
    """Nearest kept ancestor in the 32-joint tree, then shoulders re-parented to the thorax."""
    h36m = SKELETONS["h36m32"]
    keep = get_mapping("h36m32", "h36m17").indices
    new = {old: k for k, old in enumerate(keep)}
    parents = []
    for old in keep:
        p = h36m.parents[old]
        while p >= 0 and p not in new:
            p = h36m.parents[p]
        parents.append(-1 if p < 0 else new[p])
    thorax = new[13]
    for shoulder in (17, 25):
        assert parents[new[shoulder]] == new[12]  # the rule changes these two
        parents[new[shoulder]] = thorax
    assert tuple(parents) == SKELETONS["h36m17"].parents


def test_spin_and_a2m_spot_checks():
    spin, a2m = SKELETONS["spin49"], SKELETONS["a2m18"]
    assert not spin.has_tree and spin.chains == ()
    assert spin.names[:2] == ("Nose", "Neck") and spin.names[24] == "RHeel"
    assert spin.names[25] == "rankle" and spin.names[38] == "headtop(LSP)" and spin.names[48] == "rear"
    documented = ["MidHip", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
                  "Nose", "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "LHeel", "RHeel"]
    assert list(a2m.names[:17]) == documented and a2m.names[17] == "headtop(LSP)"
    assert a2m.chains == ((0, 12, 13, 14, 15), (0, 9, 10, 11, 16), (0, 1, 8, 17), (1, 5, 6, 7),
                          (1, 2, 3, 4))
    assert a2m.parents[a2m.index("LHeel")] == a2m.index("LAnkle")
    assert a2m.parents[a2m.index("headtop(LSP)")] == a2m.index("Nose")
    assert a2m.parents[a2m.index("LShoulder")] == a2m.index("Neck")


def test_t2m_spot_checks():
    t2m = SKELETONS["t2m22"]
    assert t2m.names == SKELETONS["smpl24"].names[:22]
    assert t2m.parents == (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
    assert t2m.chains[0] == (0, 2, 5, 8, 11) and t2m.chains[3] == (9, 14, 17, 19, 21)
    # The documented parents and chains are two statements of the same tree.
    assert parents_from_chains(t2m.chains, 22) == t2m.parents
    raw = t2m.offsets_array()
    np.testing.assert_array_equal(raw[[0, 1, 2, 10, 15, 16]],
                                  [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1], [0, 0, 1], [0, -1, 0]])
    np.testing.assert_array_equal(np.linalg.norm(raw[1:], axis=-1), 1.0)
    assert t2m.up_axis == "y"


# --- mirror maps ---------------------------------------------------------------------------------

@pytest.mark.parametrize("key", sorted(SKELETONS))
def test_mirror_maps_swap_left_and_right(key):
    s = SKELETONS[key]
    m = np.asarray(s.mirror)
    np.testing.assert_array_equal(m[m], np.arange(s.num_joints))
    sides = {"left": "right", "right": "left", None: None}
    for j, name in enumerate(s.names):
        assert joint_side(s.names[m[j]]) == sides[joint_side(name)], name
        assert (m[j] == j) == (joint_side(name) is None), name
    assert sum(joint_side(n) == "left" for n in s.names) >= 4


def test_mirror_pairs_spot_checks():
    # HumanML3D swap_left_right: right [2,5,8,11,14,17,19,21] <-> left [1,4,7,10,13,16,18,20].
    assert SKELETONS["t2m22"].mirror == (0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17,
                                         16, 19, 18, 21, 20)
    smplh = SKELETONS["smplh52"]
    assert smplh.mirror[22] == 37 and smplh.mirror[36] == 51 and smplh.mirror[28] == 43
    smplx = SKELETONS["smplx55"]
    assert smplx.mirror[22] == 22 and smplx.mirror[23] == 24 and smplx.mirror[25] == 40
    ntu = SKELETONS["ntu25"]
    assert ntu.mirror[4] == 8 and ntu.mirror[12] == 16 and ntu.mirror[21] == 23 and ntu.mirror[20] == 20
    h36m = SKELETONS["h36m32"]
    assert h36m.mirror[1] == 6 and h36m.mirror[16] == 24 and h36m.mirror[22] == 30
    assert h36m.mirror[23] == 31 and h36m.mirror[15] == 15
    spin = SKELETONS["spin49"]
    assert spin.mirror[25] == 30 and spin.mirror[47] == 48 and spin.mirror[37] == 37
    assert spin.mirror[2] == 5 and spin.mirror[19] == 22


def test_mirror_name_styles():
    assert mirror_name("left_eye_smplhf") == "right_eye_smplhf"
    assert mirror_name("HandTipLeft") == "HandTipRight"
    assert mirror_name("LeftHandThumb_Site") == "RightHandThumb_Site"
    assert mirror_name("L_Wrist_End") == "R_Wrist_End"
    assert mirror_name("RSmallToe") == "LSmallToe"
    assert mirror_name("lear") == "rear"
    for centre in ("pelvis", "SpineShoulder", "neck(LSP)", "headtop(LSP)", "Neck/Nose", "MidHip", "jaw"):
        assert mirror_name(centre) == centre and joint_side(centre) is None


def test_t2m_raw_offsets_are_mirror_symmetric():
    t2m = SKELETONS["t2m22"]
    raw = t2m.offsets_array()
    np.testing.assert_array_equal(raw[list(t2m.mirror)], raw * [-1, 1, 1])


# --- validation catches broken definitions --------------------------------------------------------

def _chain3(**overrides) -> dict:
    fields = dict(id="toy", names=("root", "left_a", "right_a"), parents=(-1, 0, 0))
    fields.update(overrides)
    return fields


@pytest.mark.parametrize("overrides, message", [
    (dict(names=("root", "left_a", "left_a")), "duplicate joint names"),
    (dict(parents=(-1, -1, 0)), "exactly one root"),
    (dict(parents=(-1, 2, 1)), "cycle"),
    (dict(parents=(-1, 0, 3)), "out of range"),
    (dict(parents=(-1, 0)), "2 parents for 3 joints"),
    (dict(names=("root", "left_a", "right_b")), "no mirror joint"),
    (dict(mirror=(0, 1, 2)), "expected 'right_a'"),
    (dict(mirror=(1, 2, 0)), "not an involution"),
    (dict(mirror=(0, 1, 1)), "not a permutation"),
    (dict(names=("root", "left_a", "right_a", "left_b", "right_b"), parents=(-1, 0, 0, 1, 0)),
     "does not preserve the parent"),
    (dict(chains=((0, 1),)), "every non-root joint"),
    (dict(chains=((0, 1), (1, 2))), "parent of 2 is 0"),
    (dict(raw_offsets=((0, 0, 0), (1, 0, 0))), "raw_offsets"),
    (dict(parents=None, chains=((0, 1),)), "chains need a tree"),
    (dict(up_axis="up"), "up_axis"),
])
def test_invalid_skeletons_are_rejected(overrides, message):
    with pytest.raises(ValueError, match=message):
        Skeleton(**_chain3(**overrides))


def test_skeleton_is_frozen_and_indexable():
    s = SKELETONS["ntu25"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.id = "x"
    assert s.index("SpineShoulder") == 20
    with pytest.raises(KeyError, match="no joint 'Pelvis'"):
        s.index("Pelvis")


# --- joint mappings --------------------------------------------------------------------------------

# Expected target names for each mapping: the documented subset lists (sources.md §5.1, §6.5, §6.6,
# models_dsag_umcvae.md §1.1), as names of the source skeleton unless the target renames them.
EXPECTED_INDICES = {
    ("h36m32", "h36m17"): [0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27],
    ("h36m32", "h36m_ltd22"): [2, 3, 4, 5, 7, 8, 9, 10, 12, 13, 14, 15, 17, 18, 19, 21, 22, 25, 26,
                               27, 29, 30],
    ("spin49", "a2m18"): [8, 1, 2, 3, 4, 5, 6, 7, 0, 9, 10, 11, 12, 13, 14, 21, 24, 38],
    ("smplx55", "dsag52"): list(range(22)) + list(range(25, 55)),
    ("smplx55", "smplh52"): list(range(22)) + list(range(25, 55)),
    ("smpl24", "t2m22"): list(range(22)),
    ("smplh52", "t2m22"): list(range(22)),
    ("smplx55", "t2m22"): list(range(22)),
    ("dsag52", "t2m22"): list(range(22)),
}


def test_mapping_registry_is_the_documented_set():
    assert set(MAPPINGS) == set(EXPECTED_INDICES)


@pytest.mark.parametrize("pair", sorted(EXPECTED_INDICES))
def test_mapping_indices_and_names(pair):
    mapping = get_mapping(*pair)
    source, target = get_skeleton(pair[0]), get_skeleton(pair[1])
    assert list(mapping.indices) == EXPECTED_INDICES[pair]
    assert all(0 <= j < source.num_joints for j in mapping.indices)
    assert len(mapping.indices) == target.num_joints
    if pair != ("h36m32", "h36m17"):  # the 17-joint set uses Martinez's names
        assert target.names == tuple(source.names[j] for j in mapping.indices)


def test_mapping_complements_are_the_documented_drops():
    h36m17 = set(get_mapping("h36m32", "h36m17").indices)
    assert sorted(set(range(32)) - h36m17) == [4, 5, 9, 10, 11, 16, 20, 21, 22, 23, 24, 28, 29, 30, 31]
    ltd = set(get_mapping("h36m32", "h36m_ltd22").indices)
    assert sorted(set(range(32)) - ltd) == [0, 1, 6, 11, 16, 20, 23, 24, 28, 31]
    dsag = get_mapping("smplx55", "dsag52")
    assert [get_skeleton("smplx55").names[j] for j in sorted(set(range(55)) - set(dsag.indices))] == [
        "jaw", "left_eye_smplhf", "right_eye_smplhf"]


def test_mapping_preserves_trees_where_both_have_one():
    """A joint's target parent is the mapped source parent (the h36m17 shoulders aside)."""
    for (src, dst), mapping in MAPPINGS.items():
        source, target = get_skeleton(src), get_skeleton(dst)
        if not (source.has_tree and target.has_tree) or dst == "h36m17":
            continue
        new = {old: k for k, old in enumerate(mapping.indices)}
        for k, old in enumerate(mapping.indices):
            p = source.parents[old]
            assert target.parents[k] == (-1 if p < 0 else new[p]), (src, dst, k)


def test_mapping_apply_selects_and_reorders():
    rng = np.random.default_rng(0)
    joints = rng.normal(size=(2, 5, 49, 3)).astype(np.float32)
    out = get_mapping("spin49", "a2m18").apply(joints)
    assert out.shape == (2, 5, 18, 3) and out.dtype == np.float32
    np.testing.assert_array_equal(out[:, :, 0], joints[:, :, 8])   # MidHip first
    np.testing.assert_array_equal(out[:, :, 8], joints[:, :, 0])   # Nose at position 8
    np.testing.assert_array_equal(out[:, :, 17], joints[:, :, 38])  # headtop
    rotations = rng.normal(size=(4, 55, 3, 3))
    out = get_mapping("smplx55", "dsag52").apply(rotations, axis=-3)
    assert out.shape == (4, 52, 3, 3)
    np.testing.assert_array_equal(out[:, 22], rotations[:, 25])
    with pytest.raises(ValueError, match="expects 49 joints"):
        get_mapping("spin49", "a2m18").apply(joints[..., :48, :])


def test_mapping_errors():
    with pytest.raises(KeyError, match="known: .*h36m32->h36m17"):
        get_mapping("ntu25", "smpl24")
    with pytest.raises(ValueError, match="out of range"):
        JointMapping("smpl24", "t2m22", tuple(range(21)) + (24,))
    with pytest.raises(ValueError, match="21 indices for 22"):
        JointMapping("smpl24", "t2m22", tuple(range(21)))
    with pytest.raises(KeyError, match="unknown skeleton"):
        JointMapping("smpl", "t2m22", tuple(range(22)))


# --- forward kinematics -----------------------------------------------------------------------------

@pytest.mark.parametrize("key", TREES)
def test_identity_fk_gives_cumulative_offsets(key):
    s = SKELETONS[key]
    rng = np.random.default_rng(1)
    offsets = rng.normal(size=(s.num_joints, 3))
    joints = forward_kinematics(np.broadcast_to(np.eye(3), (s.num_joints, 3, 3)), offsets, s.parents)
    for j in range(s.num_joints):
        np.testing.assert_allclose(joints[j], offsets[path_to_root(s.parents, j)].sum(0), atol=1e-12)
    np.testing.assert_allclose(offsets_from_joints(joints, s.parents), offsets, atol=1e-12)


@pytest.mark.parametrize("key", ["smplx55", "ntu25", "h36m32", "t2m22"])
def test_fk_preserves_bone_lengths_batched(key):
    s = SKELETONS[key]
    rng = np.random.default_rng(2)
    b, t, n = 3, 7, s.num_joints
    offsets = rng.normal(size=(n, 3))
    rotations = random_rotations(rng, (b, t, n))
    translation = rng.normal(size=(b, t, 3))
    joints = forward_kinematics(rotations, offsets, s.parents, translation)
    assert joints.shape == (b, t, n, 3) and joints.dtype == np.float64
    expected = np.linalg.norm(offsets, axis=-1)
    expected[s.parents.index(-1)] = 0.0
    np.testing.assert_allclose(bone_lengths(joints, s.parents), np.broadcast_to(expected, (b, t, n)),
                               atol=1e-10)
    root = s.parents.index(-1)
    np.testing.assert_allclose(joints[..., root, :], offsets[root] + translation, atol=1e-12)
    # Per-clip skeletons broadcast over frames: clip i's bones have clip i's lengths.
    per_clip = offsets * rng.uniform(0.5, 2.0, size=(b, 1, 1, 1))
    joints = forward_kinematics(rotations, per_clip, s.parents)
    lengths = bone_lengths(joints, s.parents)
    for i in range(b):
        want = np.linalg.norm(per_clip[i, 0], axis=-1)
        want[root] = 0.0
        np.testing.assert_allclose(lengths[i], np.broadcast_to(want, (t, n)), atol=1e-10)
    # Each frame equals an unbatched call.
    np.testing.assert_allclose(joints[1, 4], forward_kinematics(rotations[1, 4], per_clip[1, 0],
                                                                s.parents), atol=1e-12)


def test_fk_three_joint_chain_by_hand():
    rz90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    parents = (-1, 0, 1)
    offsets = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    # The elbow (joint 1) turns 90 degrees about z: the hand swings from (2,0,0) to (1,1,0).
    rotations = np.stack([np.eye(3), rz90, np.eye(3)])
    np.testing.assert_allclose(forward_kinematics(rotations, offsets, parents),
                               [[0, 0, 0], [1, 0, 0], [1, 1, 0]], atol=1e-12)
    # Root and elbow both turn 90 degrees, and the root moves up by 5.
    rotations = np.stack([rz90, rz90, np.eye(3)])
    np.testing.assert_allclose(forward_kinematics(rotations, offsets, parents, np.array([0, 0, 5.0])),
                               [[0, 0, 5], [0, 1, 5], [-1, 1, 5]], atol=1e-12)


def test_fk_dtype_and_shape_errors():
    s = SKELETONS["t2m22"]
    rotations = np.broadcast_to(np.eye(3, dtype=np.float32), (4, 22, 3, 3))
    offsets = s.offsets_array().astype(np.float32)
    joints = forward_kinematics(rotations, offsets, s.parents)
    assert joints.dtype == np.float32 and joints.shape == (4, 22, 3)
    assert bone_lengths(joints, s.parents).dtype == np.float32
    assert offsets_from_joints(joints, s.parents).dtype == np.float32
    assert bone_lengths(np.zeros((22, 3), dtype=int), s.parents).dtype == np.float64
    with pytest.raises(ValueError, match=r"local_rotations must be \(\.\.\., 22, 3, 3\)"):
        forward_kinematics(rotations[:, :21], offsets, s.parents)
    with pytest.raises(ValueError, match="offsets must be"):
        forward_kinematics(rotations, offsets[:21], s.parents)
    with pytest.raises(ValueError, match="root_translation"):
        forward_kinematics(rotations, offsets, s.parents, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="cycle"):
        bone_lengths(np.zeros((3, 3)), (-1, 2, 1))


# --- real data ----------------------------------------------------------------------------------------

def _shared(path: str) -> Path:
    p = SHARED / path
    if not p.exists():
        pytest.skip(f"{p} is absent (../shared)")
    return p


def test_humanml3d_sample_matches_t2m_skeleton():
    """Real new_joints/012314.npy: constant bone lengths equal to the oracle's target offsets,
    whose directions are t2m_raw_offsets; the body's left is at +x (sources.md §6.7)."""
    joints = np.load(_shared("samples/humanml3d/new_joints_012314.npy"))
    tgt = np.load(_shared("oracle/tgt_offsets.npy")).astype(np.float64)
    t2m = SKELETONS["t2m22"]
    lengths = bone_lengths(joints, t2m.parents)
    assert lengths.shape == (170, 22)
    np.testing.assert_allclose(lengths, np.broadcast_to(np.linalg.norm(tgt, axis=-1), lengths.shape),
                               atol=5e-6)
    norms = np.linalg.norm(tgt, axis=-1, keepdims=True)
    np.testing.assert_allclose(tgt[1:] / norms[1:], t2m.offsets_array()[1:], atol=1e-6)
    assert joints[0, t2m.index("left_hip"), 0] > 0 > joints[0, t2m.index("right_hip"), 0]


def test_h36m_fk_matches_reference_oracle():
    """Our FK with the §6.5 parents/offsets vs the reference expmap FK (root zeroed) on S1 walking.

    The reference uses row vectors, so its local matrices enter as transposes, and it swaps y and z
    at the end. It also adds each joint's exp-map values to the offset as millimetres (a documented
    quirk), which accounts for differences of up to about 4 mm.
    """
    rows = np.loadtxt(_shared("samples/h36m_expmap/S1/walking_1.txt"), delimiter=",",
                      dtype=np.float32)[:300].astype(np.float64)
    reference = np.load(_shared("oracle/h36m/S1_walking_1_local_fkl.npy"))[:300]
    rows[:, :6] = 0.0
    rotations = np.swapaxes(rodrigues(rows[:, 3:].reshape(-1, 32, 3)), -1, -2)
    h36m = SKELETONS["h36m32"]
    joints = forward_kinematics(rotations, h36m.offsets_array(), h36m.parents)[..., [0, 2, 1]]
    error = np.linalg.norm(joints - reference, axis=-1)
    assert error.max() < 6.0 and error.mean() < 1.5
    for a, b in ((16, 13), (24, 13), (20, 19), (23, 22), (28, 27), (31, 30)):  # coincident joints
        np.testing.assert_allclose(joints[:, a], joints[:, b], atol=1e-9)
