"""The demo DAG: toy joint clips -> mirror -> centre -> statistics -> normalise -> packs."""

from pathlib import Path

from pipeline import Dag, Source
from stages.steps import demo

dag = Dag(
    "demo",
    sources=[Source("demo_raw", pattern="*.npy")],
    stages=[demo.load_clip, demo.mirror, demo.center, demo.stats, demo.normalize, demo.pack],
    description="toy clips through every stage shape (map, expand, reduce, broadcast, group)",
)


def example_workspace(root: Path) -> dict[str, str]:
    """Generate the demo clips under ``root``; return the ``[sources]`` paths for pipeline.toml."""
    demo.write_demo_clips(str(root / "raw" / "demo"))
    return {"demo_raw": "raw/demo"}
