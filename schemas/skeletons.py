"""Reference skeletons (kinematic trees as numbers) and the joint mappings between them.

Every joint list, parent list, chain, offset table and subset below is transcribed from the
project's reference notes, which cite their upstream sources; each definition names both. Indices
are 0-based and parent -1 marks the root. ``SKELETONS``/``get_skeleton`` and
``MAPPINGS``/``get_mapping`` are the registries.

Joint names are the notes' names, verbatim, with one exception: Human3.6M's seven end-effector
joints are all called "Site" there; here each is named ``<parent name>_Site`` so names are unique.

Left/right: ``mirror_name`` swaps the side token of a name in any of the naming styles used
(``left_hip``, ``ShoulderLeft``/``LeftUpLeg``, ``LShoulder``/``L_Wrist_End``, SPIN's ``lankle``).
A skeleton's mirror map (derived from the names unless given) must pair each joint with the joint
of the mirrored name, be an involution and commute with the parent map.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stages.geometry.kinematics import topological_order

__all__ = [
    "Skeleton", "JointMapping", "SKELETONS", "MAPPINGS", "get_skeleton", "get_mapping",
    "mirror_name", "joint_side", "chains_from_parents", "parents_from_chains",
    "SMPL_24", "SMPLH_52", "SMPLX_55", "DSAG_52", "NTU_25", "H36M_32", "H36M_17", "H36M_LTD_22",
    "SPIN_49", "A2M_18", "T2M_22",
]

# --- left/right names ---------------------------------------------------------------------------

_SIDE_PATTERNS = (
    re.compile(r"(?:^|(?<=_))(left|right)(?=_|$)"),      # SMPL family: left_hip, left_eye_smplhf
    re.compile(r"(Left|Right)"),                        # Kinect, H36M: ShoulderLeft, LeftUpLeg
    re.compile(r"^(L|R)(?=[A-Z_])"),                    # OpenPose, H36M: LShoulder, L_Wrist_End
    re.compile(r"^(l|r)(?=(?:ankle|knee|hip|wrist|elbow|shoulder|eye|ear)$)"),  # SPIN: lankle, rear
)
_OPPOSITE = {"left": "right", "right": "left", "Left": "Right", "Right": "Left",
             "L": "R", "R": "L", "l": "r", "r": "l"}


def _side_token(name: str) -> re.Match | None:
    for pattern in _SIDE_PATTERNS:
        match = pattern.search(name)
        if match:
            return match
    return None


def joint_side(name: str) -> str | None:
    """'left', 'right' or None (a centre joint) for a joint name."""
    match = _side_token(name)
    if match is None:
        return None
    return "left" if match.group(1).lower().startswith("l") else "right"


def mirror_name(name: str) -> str:
    """The name of the mirrored joint: the side token swapped, centre names unchanged."""
    match = _side_token(name)
    if match is None:
        return name
    return name[:match.start(1)] + _OPPOSITE[match.group(1)] + name[match.end(1):]


# --- chains -------------------------------------------------------------------------------------

def chains_from_parents(parents: Sequence[int]) -> tuple[tuple[int, ...], ...]:
    """Split a tree into unbranched chains, each starting at the root or at a branching joint."""
    order = topological_order(parents)
    children: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    chains = []
    starts = [(order[0], c) for c in children[order[0]]]
    for start, joint in starts:  # breadth-first; the list grows while it is walked
        chain = [start, joint]
        while len(children[joint]) == 1:
            joint = children[joint][0]
            chain.append(joint)
        chains.append(tuple(chain))
        starts.extend((joint, c) for c in children[joint])
    return tuple(chains)


def parents_from_chains(chains: Sequence[Sequence[int]], num_joints: int) -> tuple[int, ...]:
    """The parent list implied by chains (consecutive entries are parent, child)."""
    parents = [-1] * num_joints
    for chain in chains:
        for parent, child in zip(chain[:-1], chain[1:]):
            if parents[child] not in (-1, parent):
                raise ValueError(f"chains give joint {child} two parents")
            parents[child] = parent
    return tuple(parents)


# --- Skeleton -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Skeleton:
    """A joint layout: names, tree, chains, mirror map and optional rest offsets.

    ``parents`` is None for keypoint sets whose sources define no tree (then chains are empty and
    only the name-based mirror map is kept). ``chains`` None derives them from the tree;
    ``mirror`` None derives it from the names. ``raw_offsets`` (J, 3) are rest offsets relative to
    the parent as the source defines them (see ``units``); ``up_axis`` is the vertical axis of the
    frame those offsets or the source's data live in.
    """

    id: str
    names: tuple[str, ...]
    parents: tuple[int, ...] | None
    chains: tuple[tuple[int, ...], ...] | None = None
    mirror: tuple[int, ...] | None = None
    raw_offsets: tuple[tuple[float, float, float], ...] | None = None
    up_axis: str | None = None
    units: str | None = None
    notes: str = ""

    def __post_init__(self) -> None:
        set_ = lambda key, value: object.__setattr__(self, key, value)  # noqa: E731 (frozen)
        set_("names", tuple(str(n) for n in self.names))
        if self.parents is not None:
            set_("parents", tuple(int(p) for p in self.parents))
        self._validate_names_and_tree()
        if self.chains is None:
            set_("chains", () if self.parents is None else chains_from_parents(self.parents))
        set_("chains", tuple(tuple(int(j) for j in c) for c in self.chains))
        if self.mirror is None:
            set_("mirror", self._mirror_from_names())
        set_("mirror", tuple(int(j) for j in self.mirror))
        if self.raw_offsets is not None:
            set_("raw_offsets", tuple(tuple(float(x) for x in row) for row in self.raw_offsets))
        self._validate()

    # accessors

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def has_tree(self) -> bool:
        return self.parents is not None

    def index(self, name: str) -> int:
        """Index of a joint by exact name."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"skeleton {self.id!r} has no joint {name!r}") from None

    def offsets_array(self) -> np.ndarray | None:
        """``raw_offsets`` as a new (J, 3) float64 array, or None."""
        return None if self.raw_offsets is None else np.array(self.raw_offsets, dtype=np.float64)

    # validation

    def _fail(self, message: str) -> None:
        raise ValueError(f"skeleton {self.id!r}: {message}")

    def _mirror_from_names(self) -> tuple[int, ...]:
        lookup = {name: j for j, name in enumerate(self.names)}
        mirror = []
        for name in self.names:
            if mirror_name(name) not in lookup:
                self._fail(f"joint {name!r} has no mirror joint {mirror_name(name)!r}")
            mirror.append(lookup[mirror_name(name)])
        return tuple(mirror)

    def _validate_names_and_tree(self) -> None:
        n = self.num_joints
        if not self.id:
            self._fail("empty id")
        if n == 0 or any(not name for name in self.names):
            self._fail("joint names must be non-empty")
        if len(set(self.names)) != n:
            dupes = sorted({name for name in self.names if self.names.count(name) > 1})
            self._fail(f"duplicate joint names {dupes}")
        if self.parents is not None:
            if len(self.parents) != n:
                self._fail(f"{len(self.parents)} parents for {n} joints")
            try:
                topological_order(self.parents)
            except ValueError as exc:
                self._fail(str(exc))

    def _validate(self) -> None:
        n = self.num_joints
        self._validate_chains()
        self._validate_mirror()
        if self.raw_offsets is not None:
            if self.parents is None:
                self._fail("raw_offsets need a tree")
            offsets = self.offsets_array()
            if offsets.shape != (n, 3) or not np.isfinite(offsets).all():
                self._fail(f"raw_offsets must be finite ({n}, 3), got {offsets.shape}")
        if self.up_axis not in (None, "x", "y", "z"):
            self._fail(f"up_axis must be 'x', 'y', 'z' or None, got {self.up_axis!r}")

    def _validate_chains(self) -> None:
        if self.parents is None:
            if self.chains:
                self._fail("chains need a tree")
            return
        covered: list[int] = []
        for chain in self.chains:
            if len(chain) < 2 or not all(0 <= j < self.num_joints for j in chain):
                self._fail(f"chain {chain} is too short or out of range")
            for parent, child in zip(chain[:-1], chain[1:]):
                if self.parents[child] != parent:
                    self._fail(f"chain {chain}: parent of {child} is {self.parents[child]}, not {parent}")
            covered.extend(chain[1:])
        non_root = [j for j, p in enumerate(self.parents) if p >= 0]
        if sorted(covered) != non_root:
            self._fail("chains must contain every non-root joint exactly once after their start")

    def _validate_mirror(self) -> None:
        n, m = self.num_joints, self.mirror
        if sorted(m) != list(range(n)):
            self._fail("mirror map is not a permutation of the joints")
        for j in range(n):
            if m[m[j]] != j:
                self._fail(f"mirror map is not an involution at joint {j}")
            if self.names[m[j]] != mirror_name(self.names[j]):
                self._fail(f"mirror maps {self.names[j]!r} to {self.names[m[j]]!r}, "
                           f"expected {mirror_name(self.names[j])!r}")
            if self.parents is not None:
                p = self.parents[j]
                if self.parents[m[j]] != (-1 if p < 0 else m[p]):
                    self._fail(f"mirror map does not preserve the parent of joint {j}")


def _subset(source: Skeleton, skeleton_id: str, keep: Sequence[int], **kwargs) -> Skeleton:
    """A skeleton made of ``source``'s joints ``keep``, in that order, keeping their names."""
    return Skeleton(id=skeleton_id, names=tuple(source.names[j] for j in keep), **kwargs)


def _mirror_from_pairs(num_joints: int, right: Sequence[int], left: Sequence[int]) -> tuple[int, ...]:
    mirror = list(range(num_joints))
    for r, left_joint in zip(right, left, strict=True):
        mirror[r], mirror[left_joint] = left_joint, r
    return tuple(mirror)


# --- SMPL family --------------------------------------------------------------------------------
# sources.md §6.1 (upstream: smplx joint names, VIBE get_smpl_joint_names,
# action2motion utils/paramUtil.py `smpl_tree`).
_SMPL_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hand", "right_hand",
)
_BODY_22 = _SMPL_NAMES[:22]
_BODY_22_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
# sources.md §6.2: per hand, index1-3, middle1-3, pinky1-3, ring1-3, thumb1-3 (smplx names).
_HAND_15 = tuple(f"{finger}{k}" for finger in ("index", "middle", "pinky", "ring", "thumb")
                 for k in (1, 2, 3))
_HANDS_30 = tuple(f"left_{h}" for h in _HAND_15) + tuple(f"right_{h}" for h in _HAND_15)
_Y_UP_REST = ("rest/model frame: y up, facing +z, body's left at +x (humanml3d_t2mgpt.md §1.1); "
              "AMASS world coordinates are z up (sources.md §4.2)")

SMPL_24 = Skeleton(
    id="smpl24",
    names=_SMPL_NAMES,
    parents=_BODY_22_PARENTS + (20, 21),
    # sources.md §6.1: humanact12 `shihao_kinematic_chain` (Action2Motion / ACTOR).
    chains=((0, 1, 4, 7, 10), (0, 2, 5, 8, 11), (0, 3, 6, 9, 12, 15), (9, 13, 16, 18, 20, 22),
            (9, 14, 17, 19, 21, 23)),
    up_axis="y",
    notes=_Y_UP_REST,
)

# sources.md §6.2 (upstream: the many consistent copies of `SMPLH_PARENTS`; AMASS SMPL+H `poses`).
_SMPLH_PARENTS = _BODY_22_PARENTS + (
    20, 22, 23, 20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35,
    21, 37, 38, 21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50)
# sources.md §6.7 / humanml3d_t2mgpt.md §1.1: `t2m_kinematic_chain` and the hand chains of the
# 52-joint variant (EricGuo5513/HumanML3D:paramUtil.py).
_T2M_BODY_CHAINS = ((0, 2, 5, 8, 11), (0, 1, 4, 7, 10), (0, 3, 6, 9, 12, 15), (9, 14, 17, 19, 21),
                    (9, 13, 16, 18, 20))
_T2M_HAND_CHAINS = ((20, 22, 23, 24), (20, 34, 35, 36), (20, 25, 26, 27), (20, 31, 32, 33),
                    (20, 28, 29, 30), (21, 43, 44, 45), (21, 46, 47, 48), (21, 40, 41, 42),
                    (21, 37, 38, 39), (21, 49, 50, 51))

SMPLH_52 = Skeleton(
    id="smplh52",
    names=_BODY_22 + _HANDS_30,
    parents=_SMPLH_PARENTS,
    chains=_T2M_BODY_CHAINS + _T2M_HAND_CHAINS,
    up_axis="y",
    notes=_Y_UP_REST + ". The mirror map pairs fingers by name; HumanML3D's 52-joint "
          "swap_left_right lists pair the hand chains by position instead (left index <-> "
          "right pinky, ...; humanml3d_t2mgpt.md §1.1)",
)

# sources.md §6.3 (upstream: smplx joint names and `smplx_parents` copies; AMASS SMPL-X `poses`).
SMPLX_55 = Skeleton(
    id="smplx55",
    names=_BODY_22 + ("jaw", "left_eye_smplhf", "right_eye_smplhf") + _HANDS_30,
    parents=_BODY_22_PARENTS + (15, 15, 15) + (
        20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38,
        21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53),
    up_axis="y",
    notes=_Y_UP_REST,
)

# models_dsag_umcvae.md §1.1 and sources.md §6.3 (upstream: skelemoa/dsag Data_preprocessing and
# `parent_array` in pose.py): SMPL-X without jaw and eyes, hands re-indexed to 22-51, SMPL-H tree.
DSAG_52 = Skeleton(
    id="dsag52",
    names=SMPLH_52.names,
    parents=_SMPLH_PARENTS,
    up_axis="y",
    notes="SMPL-X 55 with joints 22-24 (jaw, eyes) dropped; rest skeleton files/skeleton.npy is "
          "a y-up T-pose (models_dsag_umcvae.md §2.4)",
)

# --- NTU RGB+D / Kinect v2 ----------------------------------------------------------------------
# sources.md §6.4 (upstream: Microsoft Kinect v2 JointType enum; NTU naming via BABEL dutils;
# tree from the action2motion `kinect_tree` edges). Units/axes: sources.md §1.2.
NTU_25 = Skeleton(
    id="ntu25",
    names=("SpineBase", "SpineMid", "Neck", "Head", "ShoulderLeft", "ElbowLeft", "WristLeft",
           "HandLeft", "ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HipLeft",
           "KneeLeft", "AnkleLeft", "FootLeft", "HipRight", "KneeRight", "AnkleRight", "FootRight",
           "SpineShoulder", "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight"),
    parents=(-1, 0, 20, 2, 20, 4, 5, 6, 20, 8, 9, 10, 0, 12, 13, 14, 0, 16, 17, 18, 1, 7, 7, 11, 11),
    up_axis="y",
    units="m",
    notes="Kinect camera space: metres, y up, x toward the sensor's left, z along the view "
          "(sources.md §1.2). The ST-GCN 'inward' edges differ only in linking joint 0 to 1.",
)

# --- Human3.6M ----------------------------------------------------------------------------------
# sources.md §6.5 (upstream: LTD bone labels; parents from Martinez forward_kinematics.py =
# VideoPose3D; offsets from una-dinosauria/human-motion-prediction src/forward_kinematics.py).
H36M_32 = Skeleton(
    id="h36m32",
    names=("Hips", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "RightToeBase_Site",
           "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToeBase_Site", "Spine",
           "Spine1", "Neck", "Head", "Head_Site", "LeftShoulder", "LeftArm", "LeftForeArm",
           "LeftHand", "LeftHandThumb", "LeftHandThumb_Site", "L_Wrist_End", "L_Wrist_End_Site",
           "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightHandThumb",
           "RightHandThumb_Site", "R_Wrist_End", "R_Wrist_End_Site"),
    parents=(-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14, 12, 16, 17, 18, 19, 20, 19, 22,
             12, 24, 25, 26, 27, 28, 27, 30),
    raw_offsets=(
        (0, 0, 0), (-132.948591, 0, 0), (0, -442.894612, 0), (0, -454.206447, 0),
        (0, 0, 162.767078), (0, 0, 74.999437),
        (132.948826, 0, 0), (0, -442.894413, 0), (0, -454.206590, 0), (0, 0, 162.767426),
        (0, 0, 74.999948),
        (0, 0.1, 0), (0, 233.383263, 0), (0, 257.077681, 0), (0, 121.134938, 0),
        (0, 115.002227, 0),
        (0, 257.077681, 0), (0, 151.034226, 0), (0, 278.882773, 0), (0, 251.733451, 0),
        (0, 0, 0), (0, 0, 99.999627), (0, 100.000188, 0), (0, 0, 0),
        (0, 257.077681, 0), (0, 151.031437, 0), (0, 278.892924, 0), (0, 251.728680, 0),
        (0, 0, 0), (0, 0, 99.999888), (0, 137.499922, 0), (0, 0, 0)),
    up_axis="y",
    units="mm",
    notes="Offsets are in the expmap FK's internal frame (y up); the reference FK swaps y and z "
          "as its last step. Coincident joints: 16 = 24 = 13, 20 = 19, 23 = 22, 28 = 27, 31 = 30.",
)

# sources.md §6.5: VideoPose3D 17-joint subset, Martinez/3d-pose-baseline names; the parents are
# the note's computation (shoulders re-parented to the thorax).
_H36M_17_KEEP = (0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27)
H36M_17 = Skeleton(
    id="h36m17",
    names=("Hip", "RHip", "RKnee", "RFoot", "LHip", "LKnee", "LFoot", "Spine", "Thorax",
           "Neck/Nose", "Head", "LShoulder", "LElbow", "LWrist", "RShoulder", "RElbow", "RWrist"),
    parents=(-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15),
)

# sources.md §5.1 (upstream: LTD's h36motion3d dataset copies). Hips, root and spine base are
# dropped, so the 22 joints form no single tree: keypoints only.
_H36M_LTD_22_KEEP = (2, 3, 4, 5, 7, 8, 9, 10, 12, 13, 14, 15, 17, 18, 19, 21, 22, 25, 26, 27, 29, 30)
H36M_LTD_22 = _subset(H36M_32, "h36m_ltd22", _H36M_LTD_22_KEEP, parents=None, units="mm",
                      notes="LTD 3D protocol joints (32-joint names kept)")

# --- SPIN / VIBE 49 and the Action2Motion 18 ----------------------------------------------------
# sources.md §6.6 (upstream: VIBE/SPIN joint names; action2motion / ACTOR subset and chains).
SPIN_49 = Skeleton(
    id="spin49",
    names=("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
           "MidHip", "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar",
           "LEar", "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
           "rankle", "rknee", "rhip", "lhip", "lknee", "lankle", "rwrist", "relbow", "rshoulder",
           "lshoulder", "lelbow", "lwrist", "neck(LSP)", "headtop(LSP)", "pelvis(MPII)",
           "thorax(MPII)", "spine(H36M)", "jaw(H36M)", "head(H36M)", "nose", "leye", "reye",
           "lear", "rear"),
    parents=None,
    notes="0-24 OpenPose BODY_25, then 24 regressed joints; names differ from 25-48 by case only",
)

_A2M_18_KEEP = (8, 1, 2, 3, 4, 5, 6, 7, 0, 9, 10, 11, 12, 13, 14, 21, 24, 38)
# `vibe_kinematic_chain` = `uestc_kinematic_chain`; the parents follow from it.
_A2M_18_CHAINS = ((0, 12, 13, 14, 15), (0, 9, 10, 11, 16), (0, 1, 8, 17), (1, 5, 6, 7), (1, 2, 3, 4))
A2M_18 = _subset(SPIN_49, "a2m18", _A2M_18_KEEP, parents=parents_from_chains(_A2M_18_CHAINS, 18),
                 chains=_A2M_18_CHAINS, notes="Action2Motion / ACTOR VIBE subset (UESTC)")

# --- HumanML3D t2m 22 ---------------------------------------------------------------------------
# sources.md §6.7 and humanml3d_t2mgpt.md §1.1 (upstream: EricGuo5513/HumanML3D paramUtil.py
# `t2m_raw_offsets`, `t2m_kinematic_chain`; mirror lists from raw_pose_processing.ipynb
# `swap_left_right`; data conventions checked on new_joints/012314.npy).
T2M_22 = Skeleton(
    id="t2m22",
    names=_BODY_22,
    parents=_BODY_22_PARENTS,
    chains=_T2M_BODY_CHAINS,
    mirror=_mirror_from_pairs(22, right=(2, 5, 8, 11, 14, 17, 19, 21),
                              left=(1, 4, 7, 10, 13, 16, 18, 20)),
    raw_offsets=((0, 0, 0), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, -1, 0), (0, 1, 0),
                 (0, -1, 0), (0, -1, 0), (0, 1, 0), (0, 0, 1), (0, 0, 1), (0, 1, 0), (1, 0, 0),
                 (-1, 0, 0), (0, 0, 1), (0, -1, 0), (0, -1, 0), (0, -1, 0), (0, -1, 0),
                 (0, -1, 0), (0, -1, 0)),
    up_axis="y",
    units="unit directions (zero-rotation reference; bone lengths come from the data)",
    notes="HumanML3D joints: metres, y up, floor at y = 0, body's left at +x, 20 fps; target bone "
          "lengths from sample 000021",
)

SKELETONS: dict[str, Skeleton] = {s.id: s for s in (
    SMPL_24, SMPLH_52, SMPLX_55, DSAG_52, NTU_25, H36M_32, H36M_17, H36M_LTD_22, SPIN_49, A2M_18,
    T2M_22)}


def get_skeleton(skeleton_id: str) -> Skeleton:
    """The registered skeleton ``skeleton_id``; KeyError lists the known ids."""
    try:
        return SKELETONS[skeleton_id]
    except KeyError:
        raise KeyError(f"unknown skeleton {skeleton_id!r}; known: {', '.join(sorted(SKELETONS))}") from None


# --- joint mappings -----------------------------------------------------------------------------

@dataclass(frozen=True)
class JointMapping:
    """Target joint ``t`` is source joint ``indices[t]``; both skeletons must be registered."""

    source_id: str
    target_id: str
    indices: tuple[int, ...]
    notes: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "indices", tuple(int(j) for j in self.indices))
        source, target = get_skeleton(self.source_id), get_skeleton(self.target_id)
        if len(self.indices) != target.num_joints:
            raise ValueError(f"mapping {self.source_id}->{self.target_id}: {len(self.indices)} "
                             f"indices for {target.num_joints} target joints")
        if not all(0 <= j < source.num_joints for j in self.indices):
            raise ValueError(f"mapping {self.source_id}->{self.target_id}: index out of range "
                             f"0..{source.num_joints - 1}")

    def apply(self, joints, axis: int = -2) -> np.ndarray:
        """Select/reorder joints along ``axis`` of an array (..., J_source, 3) -> (..., J_target, 3).

        Use ``axis=-3`` for per-joint matrices (..., J, 3, 3).
        """
        arr = np.asarray(joints)
        expected = get_skeleton(self.source_id).num_joints
        if arr.ndim < -axis or arr.shape[axis] != expected:
            raise ValueError(f"mapping {self.source_id}->{self.target_id} expects {expected} joints "
                             f"on axis {axis}, got shape {arr.shape}")
        return np.take(arr, self.indices, axis=axis)


_FIRST_22 = tuple(range(22))
_SMPLX_TO_52 = tuple(range(22)) + tuple(range(25, 55))  # drop jaw and eyes (22-24)

MAPPINGS: dict[tuple[str, str], JointMapping] = {(m.source_id, m.target_id): m for m in (
    JointMapping("h36m32", "h36m17", _H36M_17_KEEP, "sources.md §6.5 (VideoPose3D)"),
    JointMapping("h36m32", "h36m_ltd22", _H36M_LTD_22_KEEP, "sources.md §5.1 (LTD)"),
    JointMapping("spin49", "a2m18", _A2M_18_KEEP, "sources.md §6.6 (action2motion / ACTOR)"),
    JointMapping("smplx55", "dsag52", _SMPLX_TO_52, "models_dsag_umcvae.md §1.1 (skelemoa/dsag)"),
    JointMapping("smplx55", "smplh52", _SMPLX_TO_52, "sources.md §6.3: same hands as SMPL-H"),
    JointMapping("smpl24", "t2m22", _FIRST_22, "sources.md §6.7 (HumanML3D: first 22 SMPL joints)"),
    JointMapping("smplh52", "t2m22", _FIRST_22, "sources.md §6.2/§6.7: joints 0-21 as in SMPL"),
    JointMapping("smplx55", "t2m22", _FIRST_22, "sources.md §6.3/§6.7: joints 0-21 as in SMPL"),
    JointMapping("dsag52", "t2m22", _FIRST_22, "models_dsag_umcvae.md §1.1: body 0-21"),
)}


def get_mapping(source_id: str, target_id: str) -> JointMapping:
    """The registered mapping from ``source_id`` to ``target_id``; KeyError lists the known pairs."""
    try:
        return MAPPINGS[(source_id, target_id)]
    except KeyError:
        known = ", ".join(f"{s}->{t}" for s, t in sorted(MAPPINGS))
        raise KeyError(f"no joint mapping {source_id}->{target_id}; known: {known}") from None
