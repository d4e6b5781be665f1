"""Backend plugins: discovery by entry point, load errors, and one conformance test for all."""

from __future__ import annotations

import inspect
import re
from importlib.metadata import EntryPoint
from pathlib import Path

import numpy as np
import pytest

import ieap_rt
from ieap_rt.errors import DriverError, DriverNotFound
from ieap_rt.experiment import LabConfig
from ieap_rt.materials import load as load_material
from ieap_rt.rt import backend as backend_mod
from ieap_rt.rt.backend import Backend, BackendSetup, available_backends, load_backend


def test_sim_is_registered():
    assert "sim" in available_backends()
    assert load_backend("sim").name == "sim"


def test_unknown_backend_names_the_installed_ones():
    with pytest.raises(DriverNotFound, match=r"backend 'nidaqx' is not installed \(installed: .*sim"):
        load_backend("nidaqx")


def test_broken_plugin_is_reported_with_its_name_and_cause(monkeypatch):
    ep = EntryPoint(name="broken", value="ieap_rt_no_such_module:Backend", group=backend_mod.ENTRY_POINT_GROUP)
    monkeypatch.setattr(backend_mod, "entry_points", lambda group: [ep])
    with pytest.raises(DriverError, match=r"backend 'broken' \(ieap_rt_no_such_module:Backend\) failed to load: ModuleNotFoundError"):
        load_backend("broken")


def test_plugin_that_is_not_a_backend_is_refused(monkeypatch):
    ep = EntryPoint(name="odd", value="ieap_rt.errors:IeapError", group=backend_mod.ENTRY_POINT_GROUP)
    monkeypatch.setattr(backend_mod, "entry_points", lambda group: [ep])
    with pytest.raises(DriverError, match="not an ieap_rt Backend subclass"):
        load_backend("odd")


def test_core_never_imports_a_particular_driver():
    root = Path(ieap_rt.__file__).parent
    pattern = re.compile(r"^\s*(from|import)\s+(ieap_rt\.drivers|\.+drivers)\b", re.M)
    offenders = [str(p.relative_to(root)) for p in root.rglob("*.py")
                 if p.resolve().parent.name != "drivers" and pattern.search(p.read_text())]
    assert offenders == []


@pytest.mark.parametrize("name", available_backends())
def test_backend_conformance(name):
    """Every registered backend: documented lifecycle, and (when it runs here) a full one."""
    cls = load_backend(name)
    assert issubclass(cls, Backend) and cls.name == name
    for meth, kind in (("read", "Realtime"), ("write", "Realtime"), ("wait", "Realtime"),
                       ("configure", "Setup"), ("arm", "Setup"), ("safe_stop", "eardown")):
        doc = inspect.getdoc(getattr(cls, meth)) or ""
        assert kind in doc, f"{name}.{meth} must say whether it is realtime or setup"
    setup = BackendSetup(rate_hz=10_000.0, lab=LabConfig(), material=load_material("ipmc2"), seed=3)
    be = cls(setup, {})
    try:
        be.configure()
    except DriverError as exc:
        pytest.skip(f"{name}: needs its hardware here: {exc}")
    be.arm()
    raw = be.read()
    assert isinstance(raw, list) and len(raw) == 3 and all(isinstance(v, float) for v in raw)
    for _ in range(2000):
        be.write(0.5)
        assert be.read() is raw, "read() returns the same preallocated list every sample"
    assert all(np.isfinite(raw))
    be.safe_stop()
    be.safe_stop()  # idempotent
    be.close()
    be.close()
    assert isinstance(be.describe(), str) and be.describe()
