"""A TCP proxy on 127.0.0.1 that delays every chunk the client sends by a fixed time: what an
object store far away looks like to the pipeline (tests/test_s3_store.py, bench/bench_dask.py)."""

from __future__ import annotations

import asyncio
import threading


class LatencyProxy:
    """``LatencyProxy(target_port, delay_s)``; ``start()`` returns the port it listens on."""

    def __init__(self, target_port: int, delay_s: float, target_host: str = "127.0.0.1"):
        self.target = (target_host, target_port)
        self.delay_s = delay_s
        self.port = 0
        self.requests = 0  # client chunks forwarded (about one per HTTP request)
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True, name="latency-proxy")

    def start(self) -> int:
        self._thread.start()
        self._ready.wait(10)
        return self.port

    def stop(self) -> None:
        """Close every connection while the loop still runs, then stop it."""

        async def cancel_connections() -> None:
            tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

        asyncio.run_coroutine_threadsafe(cancel_connections(), self._loop).result(10)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(10)

    def _serve(self) -> None:
        asyncio.set_event_loop(self._loop)
        server = self._loop.run_until_complete(asyncio.start_server(self._handle, "127.0.0.1", 0))
        self.port = server.sockets[0].getsockname()[1]
        self._ready.set()
        self._loop.run_forever()
        server.close()

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection(*self.target)
        except OSError:
            writer.close()
            return

        async def pipe(src: asyncio.StreamReader, dst: asyncio.StreamWriter, delay: float, upstream: bool) -> None:
            try:
                while data := await src.read(1 << 16):
                    if upstream:
                        self.requests += 1
                    if delay:
                        await asyncio.sleep(delay)
                    dst.write(data)
                    await dst.drain()
            except (ConnectionError, asyncio.CancelledError):
                pass
            finally:
                dst.close()

        try:
            await asyncio.gather(pipe(reader, up_writer, self.delay_s, True), pipe(up_reader, writer, 0.0, False))
        except asyncio.CancelledError:  # stop(): the connection is closed by its pipes
            pass
