"""A TCP relay that delays every byte by a fixed time in each direction (this kernel has no
netem). `python tcp_delay.py LISTEN_HOST LISTEN_PORT TARGET_HOST TARGET_PORT DELAY_MS`; it
prints "ready" once it listens and runs until it is stopped."""

from __future__ import annotations

import asyncio
import sys


async def pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, delay_s: float) -> None:
    """Copy reader -> writer, each chunk leaving `delay_s` after it arrived (order kept, and
    chunks stay in flight together, so the link has latency but not less bandwidth)."""
    loop = asyncio.get_running_loop()
    queue: asyncio.Queue = asyncio.Queue()

    async def send() -> None:
        while (item := await queue.get()) is not None:
            due, data = item
            await asyncio.sleep(max(0.0, due - loop.time()))
            writer.write(data)
            await writer.drain()
        writer.close()

    sender = asyncio.create_task(send())
    while data := await reader.read(65536):
        queue.put_nowait((loop.time() + delay_s, data))
    queue.put_nowait(None)
    await sender


async def main(listen_host: str, listen_port: int, host: str, port: int, delay_ms: float) -> None:
    delay_s = delay_ms / 1e3

    async def handle(r_in: asyncio.StreamReader, w_in: asyncio.StreamWriter) -> None:
        try:
            r_out, w_out = await asyncio.open_connection(host, port)
        except OSError:
            w_in.close()
            return
        await asyncio.gather(pump(r_in, w_out, delay_s), pump(r_out, w_in, delay_s), return_exceptions=True)

    server = await asyncio.start_server(handle, listen_host, listen_port)
    print("ready", flush=True)
    async with server:
        await server.serve_forever()


if __name__ == "__main__":
    a = sys.argv[1:]
    try:
        asyncio.run(main(a[0], int(a[1]), a[2], int(a[3]), float(a[4])))
    except KeyboardInterrupt:
        pass
