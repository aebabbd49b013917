"""Listener ports below the kernel's ephemeral range, so no outgoing connection can take one between the
pick and the listener's bind."""

import socket

from msgs.ports import _ephemeral_range, free_port


def test_ports_lie_outside_the_ephemeral_range_are_bindable_and_never_repeat():
    ports = [free_port() for _ in range(50)]
    assert len(set(ports)) == 50
    low, high = _ephemeral_range()
    assert all(1024 <= p < 65536 and not low <= p <= high for p in ports)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", ports[-1]))  # free: nothing holds it

