"""Raw sources -> canonical clip records: NTU RGB+D, HumanAct12 (raw and ACTOR), UESTC (ACTOR)."""

from pathlib import Path

from pipeline import Dag, Source
from stages import sources as s
from stages.mapping import humanact12_mapped

dag = Dag(
    "sources",
    sources=[
        Source("ntu", pattern="*.skeleton"),
        Source("humanact12", pattern="*.npy"),
        Source("humanact12_actor", pattern="humanact12poses.pkl", clip_id=s.release_id),
        Source("uestc", pattern="vibe_cache_refined.pkl", clip_id=s.release_id),
        Source("uestc_names", pattern="info/names.txt", clip_id=s.release_id),
        Source("uestc_frames", pattern="info/num_frames_min.txt", clip_id=s.release_id),
        Source("uestc_classes", pattern="info/action_classes.txt", clip_id=s.release_id),
        Source("body_models", pattern="*", optional=True),
    ],
    stages=[s.ntu_clip, s.humanact12_clip, s.body_model, s.humanact12_actor_clips, s.uestc_clips,
            humanact12_mapped],
    description="every raw source through its reader into canonical clip records",
)


def example_workspace(root: Path, clips: int = 12, seed: int = 0) -> dict[str, str]:
    """Synthetic raw datasets under ``root/raw`` (``motionpipe synth``; quirks are for ``synth --quirks``)."""
    from stages.synth.datasets import synthesize

    synthesize(root / "raw", ["ntu", "humanact12", "uestc"], clips, seed)
    return {"ntu": "raw/ntu", "humanact12": "raw/humanact12", "humanact12_actor": "raw/HumanAct12Poses",
            "uestc": "raw/uestc", "uestc_names": "raw/uestc", "uestc_frames": "raw/uestc",
            "uestc_classes": "raw/uestc"}
