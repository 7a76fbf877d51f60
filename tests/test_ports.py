"""free_port: the ports tests and tools hand to the processes they start."""

from __future__ import annotations

import socket

from swarm.core import ports


def test_a_free_port_is_drawn_below_the_range_the_os_hands_out_itself():
    """free_port draws below the ephemeral range, so no outgoing connection takes it before the
    process it is for binds it (seen with two test workers); it is free when drawn."""
    low = ports._ephemeral_low()
    drawn = {ports.free_port() for _ in range(20)}
    assert all(ports.LOWEST_PORT <= p < low for p in drawn) and len(drawn) > 1
    with socket.socket() as s:
        s.bind(("127.0.0.1", drawn.pop()))
