"""Shared test data: the paper's Table 1, typed in by hand from docs/domain.md §2.

Kept in the paper's units (um, MPa, mm, ...) so it can be read against the table; ``table1_si``
converts it, by hand, to the SI keys of :class:`ieap_rt.materials.Material`. Tests compare the
shipped YAML files and the models against these numbers, never against the YAML itself.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# name: (2h um, Y MPa, r0 Ohm, Wa mm, Ws mm, L mm, Le mm, Ixx kg m2, rho kg/m2, f0 Hz, xi, t degC,
#        d m2/s, C- mol/m3, r2' Ohm m, ke_s F/m, ke_a F/m, a0_s J/C, a0_a J/C)
_TABLE1_PAPER_UNITS = {
    "cpc1": (277, 140, 0.543, 18.9, 1.95, 3.03, 61.0, 1.79e-7, 0.460, 15.9, 0.0611, 22.4,
             3.44e-12, 1064, 9.98e-6, 3.76e-3, 2.99e-6, 1.39e5, -0.213),
    "ipmc2": (353, 154, 64.0, 20.8, 3.72, 2.53, 59.64, 1.71e-7, 0.650, 8.70, 0.100, 22.9,
              3.48e-11, 1068, 9.99e-6, 1.52e-3, 5.07e-7, 3.35e5, -0.0220),
    "ipmc3": (282, 658, 0.144, 20.8, 2.96, 2.22, 58.60, 1.66e-7, 0.570, 10.0, 0.135, 21.6,
              3.32e-11, 1089, 1.00e-5, 1.38e-3, 1.41e-7, 3.18e5, -0.0828),
}


def _to_si(row: tuple) -> dict[str, float]:
    (th_um, y_mpa, r0, wa_mm, ws_mm, l_mm, le_mm, ixx, rho, f0, xi, t_c, d, c, r2, kes, kea, a0s, a0a) = row
    return {
        "thickness_m": th_um * 1e-6,
        "youngs_modulus_pa": y_mpa * 1e6,
        "surface_resistance_ohm": r0,
        "actuator_width_m": wa_mm * 1e-3,
        "sensor_width_m": ws_mm * 1e-3,
        "operational_length_m": l_mm * 1e-3,
        "elongation_length_m": le_mm * 1e-3,
        "inertia_kg_m2": ixx,
        "surface_density_kg_m2": rho,
        "natural_frequency_hz": f0,
        "damping_ratio": xi,
        "room_temperature_c": t_c,
        "diffusivity_m2_s": d,
        "anion_concentration_mol_m3": c,
        "through_resistance_ohm_m": r2,
        "permittivity_sensor_f_m": kes,
        "permittivity_actuator_f_m": kea,
        "coupling_sensor_j_c": a0s,
        "coupling_actuator_j_c": a0a,
    }


@pytest.fixture(scope="session")
def table1_si() -> dict[str, dict[str, float]]:
    """Table 1 in SI units, by material name, keyed like the Material fields."""
    return {name: _to_si(row) for name, row in _TABLE1_PAPER_UNITS.items()}


# --------------------------------------------------------------------------------------------------
# the stub NI-DAQmx library (drivers/nidaqstub.c), built with gcc into a temporary directory


@pytest.fixture(scope="session")
def stub_lib_dir(tmp_path_factory):
    """A directory holding a freshly built stub libnidaqmx.so (skips where gcc is missing)."""
    from ieap_rt.drivers.nidaqstub import build, gcc_missing

    reason = gcc_missing()
    if reason:
        pytest.skip(reason)
    d = tmp_path_factory.mktemp("nidaqstub")
    build(d)
    return d


@pytest.fixture
def stub_rig(stub_lib_dir, tmp_path):
    """A stub rig for subprocesses (``ieap-rt run``): its own state file and call log in tmp_path."""
    from ieap_rt.drivers.nidaqstub import StubRig

    return StubRig(stub_lib_dir, work=tmp_path)


@pytest.fixture(scope="session")
def _stub_in_process(stub_lib_dir, tmp_path_factory):
    from ieap_rt.drivers.nidaqstub import StubRig

    rig = StubRig(stub_lib_dir, work=tmp_path_factory.mktemp("nidaqstub_state"))
    return rig, rig.activate()


@pytest.fixture
def stub_nidaq(_stub_in_process):
    """This process's nidaqmx bound to the stub; faults cleared before and after the test.

    Returns ``(rig, lib)``: ``rig.state()`` / ``rig.calls()`` read what the device holds and was told,
    ``lib.StubSetFaults(b"...")`` injects faults.
    """
    rig, lib = _stub_in_process
    lib.StubSetFaults(b"")
    lib.StubFlushLog()
    yield rig, lib
    lib.StubSetFaults(b"")
    for chan in range(32):
        lib.StubSetAi(0, chan, 0.0)


def pytest_collection_modifyitems(config, items):
    """Tests marked ``hardware`` need the lab rig: skipped with that reason unless IEAP_RT_HARDWARE=1."""
    import os

    if os.environ.get("IEAP_RT_HARDWARE") == "1":
        return
    skip = pytest.mark.skip(reason="hardware: needs the lab rig (NI PCIe-6343, Kepco BOP); set IEAP_RT_HARDWARE=1 there")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session", autouse=True)
def _design_cache(tmp_path_factory):
    """The design cache (ieap_rt.design.cache) of this test session, never the user's: set in the
    environment, so the commands the tests start share it too."""
    old = os.environ.get("IEAP_RT_CACHE_DIR")
    os.environ["IEAP_RT_CACHE_DIR"] = str(tmp_path_factory.mktemp("design_cache"))
    yield
    if old is None:
        os.environ.pop("IEAP_RT_CACHE_DIR", None)
    else:
        os.environ["IEAP_RT_CACHE_DIR"] = old


@pytest.fixture(autouse=True)
def _controller_dir(tmp_path_factory, monkeypatch):
    """Each test's own directory for the controllers ``design`` and ``run`` keep by default
    (ieap_rt.design.build.controller_dir), never the checkout's runs/controllers: set in the
    environment, so the commands a test starts use it too. A test of the default itself deletes it."""
    monkeypatch.setenv("IEAP_RT_CONTROLLER_DIR", str(tmp_path_factory.mktemp("controllers")))


#: the checkout's runs/ when the session started (pytest_sessionstart)
_RUNS_BEFORE = pytest.StashKey[dict]()


def _runs_files() -> dict[str, tuple[int, int]]:
    """Every file under the checkout's runs/ (a user's own runs included), with its size and mtime."""
    out = {}
    for f in (REPO / "runs").rglob("*"):
        try:
            st = f.lstat()
        except OSError:
            continue
        if not f.is_dir():
            out[str(f.relative_to(REPO))] = (st.st_size, st.st_mtime_ns)
    return out


def pytest_sessionstart(session):
    session.config.stash[_RUNS_BEFORE] = _runs_files()


def pytest_sessionfinish(session, exitstatus):
    """The suite leaves the checkout as it found it: a file a test added to (or changed in) runs/
    fails the session, naming the files (what was there before is the user's and stays)."""
    before = session.config.stash.get(_RUNS_BEFORE, None)
    if before is None:
        return
    after = _runs_files()
    leaked = sorted(f for f, st in after.items() if before.get(f) != st)
    if not leaked:
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    text = (f"the tests left {len(leaked)} file(s) in the checkout's runs/ (write under tmp_path, or "
            f"IEAP_RT_CONTROLLER_DIR): {', '.join(leaked[:10])}")
    if reporter is not None:
        reporter.write_sep("=", text, red=True)
    else:
        print(text)
    session.exitstatus = pytest.ExitCode.TESTS_FAILED
