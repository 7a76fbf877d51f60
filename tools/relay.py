"""A TCP relay that delays every byte by a fixed time in each direction, keeping order: the link
delay `tc netem` would add, for kernels without netem (tests/test_link_faults.py).

    python -m tools.relay --listen 127.0.0.1:17447 --to 10.0.0.1:7447 --delay-ms 20
    python -m tools.relay --listen 127.0.0.1:17447 --to 10.0.0.1:7447 --delay-ms 300 --down-delay-ms 0

`--delay-ms` delays what the client sends upstream (towards `--to`), `--down-delay-ms` what comes
back (default: the same), so a slow uplink alone can be made (tests/test_link_lag.py).
"""

from __future__ import annotations

import argparse
import asyncio
import time


async def _pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, delay_s: float) -> None:
    """Copy reader to writer, each chunk `delay_s` after it was read (a FIFO keeps order)."""
    queue: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()

    async def deliver() -> None:
        while True:
            due, data = await queue.get()
            if not data:
                break
            await asyncio.sleep(max(0.0, due - time.monotonic()))
            writer.write(data)
            await writer.drain()
        writer.close()

    sender = asyncio.create_task(deliver())
    try:
        while data := await reader.read(65536):
            queue.put_nowait((time.monotonic() + delay_s, data))
    except ConnectionError:
        pass
    finally:
        queue.put_nowait((0.0, b""))
        await sender


async def _serve(listen: tuple[str, int], to: tuple[str, int], delay_s: float, down_s: float) -> None:
    async def on_client(c_reader: asyncio.StreamReader, c_writer: asyncio.StreamWriter) -> None:
        try:
            u_reader, u_writer = await asyncio.open_connection(*to)
        except OSError:
            c_writer.close()
            return
        await asyncio.gather(_pump(c_reader, u_writer, delay_s), _pump(u_reader, c_writer, down_s),
                             return_exceptions=True)

    server = await asyncio.start_server(on_client, *listen)
    print(f"relaying {listen[0]}:{listen[1]} -> {to[0]}:{to[1]} with {delay_s * 1e3:.0f} ms up, "
          f"{down_s * 1e3:.0f} ms down", flush=True)
    async with server:
        await server.serve_forever()


def _addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return host, int(port)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--listen", required=True, help="HOST:PORT to accept on")
    ap.add_argument("--to", required=True, help="HOST:PORT to forward to")
    ap.add_argument("--delay-ms", type=float, default=20.0, help="added delay upstream (and down, by default) [ms]")
    ap.add_argument("--down-delay-ms", type=float, default=None, help="added delay downstream [ms]; default --delay-ms")
    a = ap.parse_args()
    down_ms = a.delay_ms if a.down_delay_ms is None else a.down_delay_ms
    try:
        asyncio.run(_serve(_addr(a.listen), _addr(a.to), a.delay_ms / 1e3, down_ms / 1e3))
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
