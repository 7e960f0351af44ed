"""Dataset views: what each training shard set holds (stages/shards/views.py; docs/shards.md).

* ``hml263`` (T2M-GPT, MDM): HumanML3D 263-dim ``motion`` (T, 263) and ``joints`` (T, 22, 3), with
  captions and tokens; the shipped Mean/Std and T2M-GPT's feat_bias variant as statistics.
* ``actor`` (UM-CVAE, ACTOR): SMPL rotations as PyTorch3D row-6D, axis-angle ``poses``, translation
  relative to frame 0, ``joints3d``, label ``y``; HumanAct12Poses and UESTC clips; ``actor_humanact12``
  and ``actor_uestc`` the same per dataset (UM-CVAE trains on one at a time); ``actor_babel`` the
  BABEL segments (BABEL-60 with ``[params.babel_segments] subset = "babel60"``).
* ``dsag`` / ``dsag_ha12`` (DSAG): the NTU-Xpose / HumanAct12-Xpose DSAG layout.
* ``t2m_codes`` (T2M-GPT's GPT): each clip's VQ codes with its captions (dags/train_t2mgpt.py).
"""

from stages.shards import views as v

HML263 = v.View(
    name="hml263", version="1", description="HumanML3D 263-dim features + joints + captions (T2M-GPT, MDM)",
    inputs={"features": "hml_features", "joints": "humanml3d_joints"}, build=v.hml263_sample,
    tensors={"motion": ("float32", (None, 263)), "joints": ("float32", (None, 22, 3))},
    stats={"mean": ("hml_stats", "mean"), "std": ("hml_stats", "std"),
           "t2m_mean": ("hml_stats_t2m", "mean"), "t2m_std": ("hml_stats_t2m", "std")},
    windowing={"window": 64, "unit_length": 4})  # T2M-GPT's VQ-VAE: window_size 64, unit_length 4

ACTOR = v.View(
    name="actor", version="1", description="ACTOR representation: SMPL row-6D rotations, translation, joints, y",
    inputs={"humanact12": "humanact12_actor_clips", "uestc": "uestc_clips"}, build=v.actor_sample,
    optional=frozenset({"humanact12", "uestc"}),
    tensors={"rot6d": ("float32", (None, 24, 6)), "poses": ("float32", (None, 72)),
             "translation": ("float32", (None, 3)), "joints3d": ("float32", (None, None, 3))},
    windowing={"window": 64})  # UM-CVAE's fixed T = 64 (models_dsag_umcvae.md §3.1)

ACTOR_HUMANACT12 = v.View(
    name="actor_humanact12", version="1", description="HumanAct12Poses in the ACTOR representation (UM-CVAE)",
    inputs={"humanact12": "humanact12_actor_clips"}, build=v.actor_humanact12_sample,
    tensors=ACTOR.tensors, windowing=ACTOR.windowing)
ACTOR_UESTC = v.View(
    name="actor_uestc", version="1", description="UESTC (ACTOR release) in the ACTOR representation (UM-CVAE)",
    inputs={"uestc": "uestc_clips"}, build=v.actor_uestc_sample, tensors=ACTOR.tensors, windowing=ACTOR.windowing)

ACTOR_BABEL = v.View(
    name="actor_babel", version="1", description="BABEL segments (BABEL-60/120) in the ACTOR representation (UM-CVAE)",
    inputs={"segment": "babel_segments"}, build=v.actor_babel_sample, tensors=ACTOR.tensors, windowing=ACTOR.windowing)

_DSAG_TENSORS = {"x": ("float32", (None, 2, 52, 3)), "rot6d": ("float32", (None, 2, 52, 6)),
                 "mean_pose": ("float32", (2, 52, 3)), "root_residual": ("float32", (None, 6)),
                 "wrists": ("float32", (None, 12)), "length_code": ("float32", (None, 1)),
                 "mask": ("bool", (None, 2))}
DSAG = v.View(name="dsag", version="1", description="NTU-Xpose in DSAG's layout",
              inputs={"dsag": "ntu_xpose_dsag"}, build=v.dsag_sample, tensors=_DSAG_TENSORS)
DSAG_HA12 = v.View(name="dsag_ha12", version="1", description="HumanAct12-Xpose in DSAG's layout",
                   inputs={"dsag": "ha12_xpose_dsag"}, build=v.dsag_sample, tensors=_DSAG_TENSORS)

def _code_sample(tokens):
    from stages.steps.t2mgpt import code_sample

    return code_sample(tokens)


T2M_CODES = v.View(name="t2m_codes", version="1", description="T2M-GPT VQ codes per clip + captions (GPT training)",
                   inputs={"tokens": "t2mgpt_tokens"}, build=_code_sample, tensors={"codes": ("int64", (None,))})

VIEWS = {view.name: view for view in (HML263, ACTOR, ACTOR_HUMANACT12, ACTOR_UESTC, ACTOR_BABEL, DSAG, DSAG_HA12,
                                      T2M_CODES)}
# The DAG that builds each view's shards (export shards --view NAME reads that DAG's outputs).
VIEW_DAGS = {"hml263": "humanml3d", "actor": "sources", "actor_humanact12": "sources", "actor_uestc": "sources",
             "actor_babel": "sources",
             "dsag": "ntu_xpose", "dsag_ha12": "humanact12_xpose",
             "t2m_codes": "train_t2mgpt"}
