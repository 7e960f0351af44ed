"""The synthetic workspace's whole `all` DAG with its blobs and every source on a local S3 server
(moto, 127.0.0.1) against the same build on local disk, both with the process executor (2
workers): wall time of each, whether the state digests agree, and whether the HumanML3D exports
are byte-identical (docs/scale-out.md). About 6 minutes on 2 cores.

    .venv/bin/python bench/bench_s3_all.py /tmp/s3-all      # the folder is emptied first
"""
import hashlib, os, re, shutil, subprocess, sys, time
from pathlib import Path

import fsspec
from moto.server import ThreadedMotoServer

REPO = Path(__file__).resolve().parent.parent
root = Path(sys.argv[1] if len(sys.argv) > 1 else "build/s3-all").resolve()
shutil.rmtree(root, ignore_errors=True); root.mkdir(parents=True)
import logging; logging.getLogger("werkzeug").setLevel(logging.ERROR)
server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False); server.start()
endpoint = "http://127.0.0.1:%d" % server.get_host_and_port()[1]
env = {**os.environ, "AWS_ACCESS_KEY_ID": "t", "AWS_SECRET_ACCESS_KEY": "t", "AWS_DEFAULT_REGION": "us-east-1",
       "AWS_EC2_METADATA_DISABLED": "true", "FSSPEC_S3_ENDPOINT_URL": endpoint, "FSSPEC_S3_KEY": "t", "FSSPEC_S3_SECRET": "t"}
os.environ.update(env)
fsspec.config.conf["s3"] = {"endpoint_url": endpoint, "key": "t", "secret": "t"}
fs = fsspec.filesystem("s3"); fs.mkdir("allcheck")
def mp(*a):
    t = time.perf_counter(); out = subprocess.run([sys.executable, "-m", "pipeline", *a], cwd=REPO, env=env, capture_output=True, text=True)
    print(" ".join(a[:4]), "->", out.returncode, f"{time.perf_counter() - t:.0f} s", out.stdout.strip().splitlines()[:1], out.stderr[-300:] if out.returncode else "")
    return out
local, remote = root / "local", root / "remote"
mp("init", str(local), "--synthetic")
shutil.copytree(local, remote, ignore=shutil.ignore_patterns(".motionpipe", "raw"))
fs.put(str(local / "raw") + "/", "allcheck/raw/", recursive=True)
toml = remote / "pipeline.toml"
toml.write_text(re.sub(r'path = "raw/', 'path = "s3://allcheck/raw/', toml.read_text()).replace("[store]\n", '[store]\nblobs = "s3://allcheck/store"\n', 1))
mp("-C", str(local), "-q", "run", "--executor", "process", "--workers", "2")
mp("-C", str(remote), "-q", "run", "--executor", "process", "--workers", "2")
stamps = [subprocess.run([sys.executable, "-m", "pipeline.stamp", str(w)], cwd=REPO, env=env, capture_output=True, text=True).stdout.strip() for w in (local, remote)]
print("state digests equal:", stamps[0] == stamps[1], stamps)
digests = []
for w in (local, remote):
    mp("-C", str(w), "export", "hml3d", "--out", str(w / "HumanML3D"))
    h = hashlib.sha256()
    for p in sorted((w / "HumanML3D").rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(w)).encode()); h.update(p.read_bytes())
    digests.append(h.hexdigest())
print("hml3d exports identical:", digests[0] == digests[1], digests)
server.stop()
