"""Test tiers. ``pytest -m "not slow"`` is the unit tier, seconds on two cores: the pure core
and the in-process protocol tests. ``slow`` are the end-to-end flights, through processes,
sockets, ptys, a broker or PX4, and the in-process flights and property runs that take a second or
more (marked one by one); the README's command runs both."""

from __future__ import annotations

import pytest

END_TO_END_MODULES = frozenset(
    {
        "test_batch_end_to_end",
        "test_client_sequence",
        "test_fleet",
        "test_fly",
        "test_fly_links",
        "test_fly_mqtt",
        "test_input_fuzz",
        "test_interop_mavsdk",
        "test_interop_pymavlink",
        "test_monitor",
        "test_mqtt",
        "test_mqtt_security",
        "test_px4_sitl",
        "test_signing",
        "test_vehicle_faults",
        "test_vehicle_fuzz",
    }
)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module.__name__.rpartition(".")[2] in END_TO_END_MODULES:
            item.add_marker(pytest.mark.slow)
