"""The start-up check of the vector target: decision rule, cache, application, one real measurement."""

from __future__ import annotations

import json
import os

import pytest

from soaprl.rl import simd_target as st

#: The cart-pole lanes' self-test, as the task names it to the core.
SELFTEST = "soaprl.tasks.cartpole.selftest:measure"


def _fig(t_lanes: float, t_scalar: float = 1.0, agree: bool = True) -> dict:
    return {"agree": agree, "t_lanes": t_lanes, "t_scalar": t_scalar}


def test_decide_keeps_the_fastest_agreeing_candidate() -> None:
    figures = {("host", 4): _fig(0.5), ("host", 8): _fig(0.3), ("haswell", 8): _fig(0.1, agree=False)}
    best, why = st.decide(figures)
    assert best == ("host", 8)
    assert "disagrees" in why and "x8 3.33x" in why


def test_decide_wants_a_margin_before_leaving_the_host_target() -> None:
    near = {("host", 8): _fig(0.300), ("haswell", 8): _fig(0.290)}
    best, why = st.decide(near)
    assert best == ("host", 8) and why.startswith("host target kept: haswell x8 faster by less than 5%")
    far = {("host", 8): _fig(0.300), ("haswell", 8): _fig(0.200)}
    assert st.decide(far)[0] == ("haswell", 8)


def test_decide_with_nothing_usable() -> None:
    best, why = st.decide({("host", 8): _fig(2.0), ("host", 4): {"error": "boom"}})
    assert best is None and "boom" in why and "no candidate" in why


def test_measured_once_cached_and_applied(tmp_path, monkeypatch, capsys) -> None:  # noqa: ANN001
    monkeypatch.setenv("SOAPRL_SIMD_CACHE", str(tmp_path / "simd.json"))
    for name in ("NUMBA_CPU_NAME", "SOAPRL_SIMD_WIDTH", "SOAPRL_SIMD_TUNE", st._FROM_CACHE):
        monkeypatch.setenv(name, "")  # recorded, so what apply_cached sets is undone after the test
        monkeypatch.delenv(name)
    monkeypatch.setattr(st, "_applied", {})
    calls = []

    def fake(cpu_name: str, width: int, selftest: str) -> dict:
        assert selftest == SELFTEST
        calls.append((cpu_name, width))
        return _fig(0.1 if (cpu_name, width) == ("haswell", 4) else 0.3)

    monkeypatch.setattr(st, "measure_candidate", fake)
    monkeypatch.setattr(st, "candidates", lambda: [("host", 8), ("haswell", 4)])
    assert "not measured" in st.describe()
    line = st.ensure_measured(8, SELFTEST)
    assert line is not None and line.startswith("SIMD target haswell x4: fastest agreeing candidate")
    assert "next process" in capsys.readouterr().err
    assert sorted(calls) == [("haswell", 4), ("haswell", 4), ("host", 8), ("host", 8)]  # two rounds
    assert st.ensure_measured(8, SELFTEST) is None and len(calls) == 4  # cached: not measured again
    data = json.loads((tmp_path / "simd.json").read_text())
    assert data["choices"][st.cpu_key()]["width"] == 4
    assert st.describe() == line and st.chosen_width(8) == 4
    monkeypatch.setattr(st, "_numba_loaded", lambda: False)
    st.apply_cached()
    assert os.environ["NUMBA_CPU_NAME"] == "haswell" and os.environ["SOAPRL_SIMD_WIDTH"] == "4"
    assert st.describe() == line  # applied by the cache, not "set by the environment"
    monkeypatch.setattr(st, "_applied", {})
    assert st.describe() == line  # a child process: told by the inherited SOAPRL_SIMD_FROM_CACHE
    monkeypatch.delenv(st._FROM_CACHE)
    assert st.describe().startswith("SIMD target set by the environment")  # the user's own


def test_an_unwritable_cache_means_the_defaults(tmp_path, monkeypatch, capsys) -> None:  # noqa: ANN001
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("SOAPRL_SIMD_CACHE", str(blocker / "sub" / "simd.json"))  # under a file
    for name in ("NUMBA_CPU_NAME", "SOAPRL_SIMD_WIDTH", "SOAPRL_SIMD_TUNE", st._FROM_CACHE):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(st, "_applied", {})
    monkeypatch.setattr(st, "measure_candidate", lambda *c: pytest.fail("measured without a cache"))
    assert st.ensure_measured(8, SELFTEST) is None
    assert "cannot write" in capsys.readouterr().err


def test_a_broken_cache_means_the_defaults(tmp_path, monkeypatch) -> None:  # noqa: ANN001
    path = tmp_path / "simd.json"
    path.write_text("{not json")
    monkeypatch.setenv("SOAPRL_SIMD_CACHE", str(path))
    assert st.cached_choice() is None and st.chosen_width(8) == 8


def test_one_candidate_measured_in_a_subprocess() -> None:
    got = st.measure_candidate("host", 8, SELFTEST)
    assert "error" not in got, got
    assert got["agree"] and got["t_lanes"] > 0 and got["t_scalar"] > 0


def test_width_setting_is_checked(monkeypatch) -> None:  # noqa: ANN001
    from soaprl.errors import SoaprlError
    from soaprl.rl import simd

    monkeypatch.setenv("SOAPRL_SIMD_WIDTH", "5")
    with pytest.raises(SoaprlError, match="SOAPRL_SIMD_WIDTH='5'"):
        simd._width_from_env()
