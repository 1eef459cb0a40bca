"""Property: every mutation of every field of every bundled mission and vehicle preset either
loads (``check`` exits 0 and ``fly`` prepares it without a socket) or is refused with exit 2 and
one line naming the file and the key, by ``check`` and ``fly`` alike, before anything is armed;
never a traceback, never a hang.

The mutation engine is the one ``tools/fuzz_inputs.py`` runs at scale.
"""

from __future__ import annotations

import math
import sys
from datetime import timedelta
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import fuzz_inputs

from offboard.input_file import join_key_path

FIELDS = [(source, path) for source in fuzz_inputs.sources() for path in fuzz_inputs.field_paths(source)]


def test_the_fields_cover_every_file_and_the_optional_keys():
    names = {(source.kind, source.name) for source, _ in FIELDS}
    assert {("mission", "figure8"), ("mission", "waypoints"), ("vehicle", "x500"), ("vehicle", "px4_sih")} <= names
    figure8 = {path for source, path in FIELDS if source.name == "figure8"}
    # present keys, list elements, and schema keys the file leaves out
    assert {
        ("segments", 1, "period"),
        ("segments", 1, "center", 2),
        ("limits", "max_tilt"),
        ("geofence", "radius"),
        ("land", "settle"),
        ("segments", 0, "position"),
    } <= figure8
    x500 = {path for source, path in FIELDS if source.name == "x500"}
    assert {("thrust", "omega_max"), ("thrust", "omega_min"), ("rotors", 3, "spin"), ("gravity",)} <= x500


@pytest.mark.parametrize("source, path", FIELDS, ids=[f"{s.kind}-{s.name}-{join_key_path(p)}" for s, p in FIELDS])
def test_a_mutated_field_loads_or_is_refused_naming_it(source, path, tmp_path_factory):
    directory = tmp_path_factory.mktemp("mutant")

    # Each example is bounded twice: the deadline fails a slow one, the engine's own timer
    # turns a hang into a "hang" outcome instead of a stuck test. The extremes of the issue
    # (nan, 1e308 in every field) are always among the examples.
    @settings(
        max_examples=3,
        deadline=timedelta(seconds=20),
        database=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow],
    )
    @given(mutation=fuzz_inputs.mutations(fuzz_inputs.get_path(source.data, path)))
    @example(mutation=("set", math.nan))
    @example(mutation=("set", 1e308))
    @example(mutation=("set", -1e308))
    def mutate(mutation):
        outcome = fuzz_inputs.run_mutant(source, path, mutation, directory, timeout=60.0)
        assert outcome.status in ("loaded", "refused"), (
            f"{source.kind} {source.name}, {fuzz_inputs.describe_mutation(path, mutation)}: "
            f"{outcome.status}: {outcome.detail}"
        )

    mutate()


def test_scaled_values_load_and_out_of_range_ones_are_refused(tmp_path):
    """The engine's verdicts are the ones expected for a few known mutants."""
    figure8 = next(s for s, _ in FIELDS if s.name == "figure8")
    loaded = fuzz_inputs.run_mutant(figure8, ("segments", 1, "period"), ("scale", 1.01), tmp_path)
    assert loaded.status == "loaded", loaded.detail
    refused = fuzz_inputs.run_mutant(figure8, ("segments", 1, "period"), ("scale", 0.1), tmp_path)
    assert refused.status == "refused" and "segments[1] (figure8)" in refused.detail, refused.detail
    missing = fuzz_inputs.run_mutant(figure8, ("segments", 1, "center"), ("delete",), tmp_path)
    assert missing.status == "refused" and "center: Field required" in missing.detail
    x500 = next(s for s, _ in FIELDS if s.name == "x500")
    huge = fuzz_inputs.run_mutant(x500, ("thrust", "omega_max"), ("set", 1e308), tmp_path)
    assert huge.status == "refused" and "omega_max" in huge.detail and "vehicle.yaml" in huge.detail


def test_a_number_written_as_text_stays_text_in_the_mutant_and_is_refused(tmp_path):
    """``1e-09`` as text: PyYAML would write it plain, which the files' loader reads back as the
    number (YAML 1.2), and the mutant would load as if the engine had found a hole."""
    crazyflie = next(s for s, _ in FIELDS if s.name == "crazyflie")
    quoted = fuzz_inputs.run_mutant(crazyflie, ("rotor_inertia",), ("quote", "1e-09"), tmp_path)
    assert quoted.status == "refused" and "rotor_inertia" in quoted.detail, quoted.detail
