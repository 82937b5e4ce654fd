"""SocketCAN tier: tests marked ``socketcan`` need a SocketCAN interface ``vcan0`` (a host with the
vcan module, or inside ``scripts/vcan-uml``, which boots a User-Mode Linux kernel with it) and
root for ``ip link`` (the link down/up tests).  Elsewhere they skip with the reason."""

from __future__ import annotations

import pytest

from tests.helpers.vcan import vcan_available


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    ok, why = vcan_available()
    if ok:
        return
    skip = pytest.mark.skip(reason=why)
    for item in items:
        if item.get_closest_marker("socketcan") is not None:
            item.add_marker(skip)
