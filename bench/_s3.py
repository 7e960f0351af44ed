"""A local S3-protocol server for the benchmarks (moto's server mode on 127.0.0.1, throw-away
credentials), and pointing fsspec's ``s3`` at it here and in worker processes."""

from __future__ import annotations

import contextlib
import logging
import os
from typing import Any, Iterator

CREDENTIALS = {"AWS_ACCESS_KEY_ID": "bench", "AWS_SECRET_ACCESS_KEY": "bench", "AWS_DEFAULT_REGION": "us-east-1",
               "AWS_EC2_METADATA_DISABLED": "true", "FSSPEC_S3_KEY": "bench", "FSSPEC_S3_SECRET": "bench"}


@contextlib.contextmanager
def local_s3() -> Iterator[int]:
    """A moto S3 server for the block; yields its port (fsspec points at it, see :func:`use_endpoint`)."""
    from moto.server import ThreadedMotoServer

    logging.getLogger("werkzeug").setLevel(logging.ERROR)  # moto's server logs every request
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    os.environ.update(CREDENTIALS)
    port = server.get_host_and_port()[1]
    try:
        use_endpoint(f"http://127.0.0.1:{port}")
        yield port
    finally:
        server.stop()


def use_endpoint(endpoint: str) -> Any:
    """Send fsspec's ``s3`` (this process, and worker processes started later, which read
    ``FSSPEC_S3_ENDPOINT_URL`` at import) to ``endpoint``; returns a fresh s3 filesystem."""
    import fsspec

    os.environ["FSSPEC_S3_ENDPOINT_URL"] = endpoint
    fsspec.config.conf["s3"] = {"endpoint_url": endpoint, "key": "bench", "secret": "bench"}
    return fsspec.filesystem("s3", skip_instance_cache=True)
