"""Release-size rehearsal: a fresh workspace at fraction F of the releases, then the `all` DAG and
the incremental commands users run, measured (docs/scale.md).

    .venv/bin/python bench/bench_scale.py --scale 0.01            # make bench runs this size
    .venv/bin/python bench/bench_scale.py --scale 0.1 --keep /data/rehearsal

Sources: the release-shaped ones of ``motionpipe synth --scale`` (NTU-120, HumanAct12 with ACTOR's
pickle, UESTC, Human3.6M, AMASS with BABEL and the HumanML3D index and texts, ExPose outputs of
the NTU-X front views). Training stages run the ``tiny``
presets for ``--steps`` steps: the rehearsal measures the data path, not training.

Steps, each timed: synth; cold ``run``; no-op ``run``; ``plan``; one raw NTU file edited, then
``run``; one AMASS file edited, then ``run``; ``verify``; ``gc``; a changed parameter, ``run`` and
``gc`` (what it frees). Printed: wall time per stage and in total, clips/s and MB/s of the
source stage, peak RSS of the coordinator and of the largest worker, blob-store bytes and file
count, manifest bytes, and the rerun count and wall time of the edit.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from _toy import REPO

from stages.synth.amass_writer import write_npz_deterministic

RELEASE_SHAPED = ("ntu", "humanact12", "uestc", "h36m", "amass", "babel", "humanml3d", "expose")
# synth source -> (workspace source, folder under raw/) pairs it configures
SOURCE_PATHS = {
    "ntu": [("ntu", "ntu")],
    "humanact12": [("humanact12", "humanact12"), ("humanact12_actor", "HumanAct12Poses")],
    "uestc": [(name, "uestc") for name in ("uestc", "uestc_names", "uestc_frames", "uestc_classes")],
    "h36m": [("h36m_expmap", "h36m/dataset"), ("h36m_d3", "h36m"), ("h36m_videopose3d", "h36m")],
    "amass": [("amass", "amass")],
    "babel": [("babel", "babel/babel_v1.0_release"), ("babel_labels", "babel")],
    "humanml3d": [("hml_index", "humanml3d"), ("hml_texts", "humanml3d"), ("hml_splits_files", "humanml3d")],
    "expose": [("expose", "xpose/expose")],
}
# source stage -> the raw folder it reads (for its MB/s)
SOURCE_STAGES = {"ntu_clip": "ntu", "humanact12_clip": "humanact12", "humanact12_actor_clips": "HumanAct12Poses",
                 "uestc_clips": "uestc", "h36m_expmap_clip": "h36m/dataset", "amass_clips": "amass",
                 "babel_sequences": "babel", "hml_index_rows": "humanml3d",
                 "ntu_expose_npz": "xpose/expose"}


def sources_toml(sources: list[str]) -> str:
    """``[sources.*]`` tables of the workspace for the synth sources written."""
    return "".join(f'[sources.{name}]\npath = "raw/{folder}"\n' for src in sources for name, folder in SOURCE_PATHS[src])


def params_toml(steps: int) -> str:
    """The demo's training/evaluation tables with ``steps`` steps and one seed."""
    from dags.all import short_params
    from pipeline.scaffold import params_tables

    return params_tables(short_params(steps))


class PeakRss:
    """Polls the command's process tree: peak RSS of the coordinator and of its largest child."""

    def __init__(self, pid: int, every: float = 0.2):
        import psutil

        self.root = psutil.Process(pid)
        self.coordinator = 0
        self.worker = 0
        self.worker_peak_at = 0.0  # wall-clock time (time.time()) at which the worker peak was reached
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, args=(every,), daemon=True)
        self._thread.start()

    def _poll(self, every: float) -> None:
        import psutil

        while not self._stop.is_set():
            try:
                self.coordinator = max(self.coordinator, self.root.memory_info().rss)
                for child in self.root.children(recursive=True):
                    rss = child.memory_info().rss
                    if rss > self.worker:
                        self.worker, self.worker_peak_at = rss, time.time()
            except psutil.Error:
                pass
            self._stop.wait(every)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def motionpipe(ws: Path, *args: str, log_json: bool = False) -> tuple[float, subprocess.CompletedProcess, PeakRss]:
    command = [sys.executable, "-m", "pipeline", *(["--log-json"] if log_json else []), "-C", str(ws), *args]
    start = time.perf_counter()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}  # as on a user's machine
    proc = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    rss = PeakRss(proc.pid)
    out, err = proc.communicate()
    rss.stop()
    seconds = time.perf_counter() - start
    done = subprocess.CompletedProcess(command, proc.returncode, out, err)
    if proc.returncode not in (0,):
        raise SystemExit(f"motionpipe {' '.join(args)} exited {proc.returncode}\n{out[-2000:]}\n{err[-4000:]}")
    return seconds, done, rss


def stage_times(stderr: str) -> list[dict]:
    """The ``stage_end`` events of a ``--log-json`` run, each with its ``start`` time added."""
    events, starts = [], {}
    for line in stderr.splitlines():
        if line.startswith("{"):
            event = json.loads(line)
            if event.get("event") == "stage_start":
                starts[event["stage"]] = event["time"]
            elif event.get("event") == "stage_end":
                events.append(dict(event, start=starts.get(event["stage"], event["time"])))
    return events


def stage_at(events: list[dict], when: float) -> str:
    """The stage that was running at wall-clock time ``when`` ("" if none was)."""
    return next((e["stage"] for e in events if e["start"] <= when <= e["time"]), "")


def tree_size(folder: Path) -> tuple[int, int]:
    """(bytes, files) under ``folder``."""
    total = count = 0
    for root, _, files in os.walk(folder):
        for name in files:
            total += os.path.getsize(os.path.join(root, name))
            count += 1
    return total, count


def stage_bytes(manifest: Path) -> list[tuple[str, int]]:
    """(stage, bytes of its current outputs), largest first."""
    import sqlite3

    with sqlite3.connect(f"file:{manifest}?mode=ro", uri=True) as db:
        return db.execute("SELECT o.stage, SUM(a.nbytes) FROM outputs o JOIN artifacts a ON a.digest = o.digest "
                          "GROUP BY o.stage ORDER BY 2 DESC").fetchall()


def mib(n: float) -> str:
    return f"{n / 2**20:.0f} MiB"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scale", type=float, default=0.01, help="fraction of the releases (default 0.01)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--steps", type=int, default=3, help="training steps of each training stage")
    parser.add_argument("--keep", metavar="DIR", help="build the workspace in DIR and keep it")
    parser.add_argument("--sources", nargs="+", choices=RELEASE_SHAPED, default=list(RELEASE_SHAPED),
                        help="release-shaped sources to write and configure (default: all)")
    parser.add_argument("--ntu60", action="store_true", help="NTU-60's names instead of NTU-120's (synth --ntu60)")
    args = parser.parse_args()

    ws = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="mp-scale-"))
    if ws.exists() and any(ws.iterdir()):
        raise SystemExit(f"{ws} is not empty")
    ws.mkdir(parents=True, exist_ok=True)
    try:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "pipeline", "synth", "--out", str(ws / "raw"), "--scale",
                        str(args.scale), "--sources", *args.sources, *(["--ntu60"] if args.ntu60 else [])],
                       cwd=REPO, check=True, capture_output=True)
        synth_s = time.perf_counter() - t0
        raw = {folder: tree_size(ws / "raw" / folder) for folder in SOURCE_STAGES.values()
               if (ws / "raw" / folder).is_dir()}
        raw_total = sum(b for b, _ in raw.values())
        (ws / "pipeline.toml").write_text(
            f'[store]\npath = ".motionpipe"\n[executor]\nkind = "process"\nworkers = {args.workers}\n'
            f'[run]\ndag = "all"\n' + sources_toml(args.sources) + params_toml(args.steps))
        print(f"scale {args.scale}: raw " + ", ".join(f"{folder} {n} files {mib(b)}" for folder, (b, n) in raw.items())
              + f"; synth {synth_s:.1f} s ({raw_total / synth_s / 1e6:.0f} MB/s)")

        cold_s, cold, rss = motionpipe(ws, "run", log_json=True)
        events = stage_times(cold.stderr)
        print(f"cold run: {cold_s:.1f} s; peak RSS coordinator {mib(rss.coordinator)}, largest worker "
              f"{mib(rss.worker)} (reached during {stage_at(events, rss.worker_peak_at) or 'no stage'})")
        for e in sorted(events, key=lambda e: -e["seconds"])[:12]:
            if e["executed"] or e["seconds"] > 0.05:
                print(f"  {e['stage']:<24} {e['seconds']:8.2f} s  {e['executed']:>7} executed")
        for stage, folder in SOURCE_STAGES.items():
            e = next((e for e in events if e["stage"] == stage), None)
            if e and e["seconds"] and folder in raw:
                rate = f"{e['executed'] / e['seconds']:.0f} units/s, " if e["executed"] > 1 else ""
                print(f"  {stage}: {rate}{raw[folder][0] / e['seconds'] / 1e6:.0f} MB/s of raw input")
        store = ws / ".motionpipe"
        blob_bytes, blob_files = tree_size(store / "cas")
        manifest_bytes = sum(os.path.getsize(p) for p in store.glob("manifest.sqlite*"))
        print(f"store: blobs {mib(blob_bytes)} in {blob_files} files, manifest {mib(manifest_bytes)}")
        for stage, nbytes in stage_bytes(store / "manifest.sqlite")[:8]:
            print(f"  {stage:<24} {mib(nbytes):>10}")

        for label, command in (("no-op run", ["run"]), ("plan", ["plan"])):
            seconds = min(motionpipe(ws, *command)[0] for _ in range(3))
            print(f"{label}: {seconds:.2f} s (best of 3)")

        skeletons = sorted((ws / "raw" / "ntu").glob("*.skeleton"))
        if skeletons:
            victim = skeletons[len(skeletons) // 2]
            text = victim.read_bytes()
            victim.write_bytes(text.replace(b" 2\r\n", b" 1\r\n", 1))  # one joint's tracking state: new bytes
            edit_s, edit, _ = motionpipe(ws, "run")
            print(f"one NTU file edited ({victim.name}): {edit_s:.2f} s, {edit.stdout.splitlines()[0]}")

        amass = sorted((ws / "raw" / "amass").rglob("*_poses.npz"))
        if amass:
            victim = amass[len(amass) // 2]
            with np.load(victim) as data:
                arrays = {k: data[k] for k in data.files}
            arrays["trans"] = arrays["trans"] + np.array([0.0, 0.0, 0.001])  # 1 mm higher: new bytes
            write_npz_deterministic(victim, arrays)
            edit_s, edit, _ = motionpipe(ws, "run")
            print(f"one AMASS file edited ({victim.relative_to(ws / 'raw' / 'amass')}): {edit_s:.2f} s, "
                  f"{edit.stdout.splitlines()[0]}")

        verify_s = motionpipe(ws, "verify")[0]
        gc_s, gc, _ = motionpipe(ws, "gc")
        print(f"verify: {verify_s:.1f} s; gc: {gc_s:.1f} s ({gc.stdout.strip()})")

        # A changed parameter makes the old outputs unreachable; gc frees them.
        if "h36m" not in args.sources:
            return
        with (ws / "pipeline.toml").open("a") as toml:
            toml.write('[params.h36m_expmap_clip]\nfk = "martinez"\n')
        param_s, param, _ = motionpipe(ws, "run")
        gc_s, gc, _ = motionpipe(ws, "gc")
        print(f"h36m_expmap_clip fk changed: run {param_s:.1f} s ({param.stdout.splitlines()[0]}); "
              f"gc {gc_s:.1f} s ({gc.stdout.strip()})")
    finally:
        if not args.keep:
            shutil.rmtree(ws, ignore_errors=True)


if __name__ == "__main__":
    main()
