"""The controller design report: its plotted sampled loop has the design check's margins, and the
PNGs are written by `genu characterize design --out`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.identify import cli
from controller.identify.design_report import DesignReport, design_report, write_design_plots

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def report() -> DesignReport:
    return design_report(3)


def test_plotted_loop_has_the_design_checks_margins(report: DesignReport) -> None:
    for loop, check in zip(report.loops, (report.synthesised, report.published), strict=True):
        assert loop.gain_margin_db == pytest.approx(check.gain_margin_db, abs=0.05)
        assert loop.phase_margin_deg == pytest.approx(check.phase_margin_deg, abs=0.1)
        assert loop.crossover_hz == pytest.approx(check.crossover_hz, rel=1e-3)
        # |L| is 1 at the crossover the check reports.
        i = int(np.argmin(np.abs(loop.frequency_hz - check.crossover_hz)))
        assert abs(loop.response[i]) == pytest.approx(1.0, rel=0.05)


def test_weights_bound_s_and_ks_by_gamma(report: DesignReport) -> None:
    # Mixed sensitivity (CEP 2015 sec. 4.3): |W_e S| and |W_u K S| stay below gamma.
    assert np.max(np.abs(report.we * report.sensitivity)) <= report.gamma * 1.01
    assert np.max(np.abs(report.wu * report.control_sensitivity)) <= report.gamma * 1.01
    assert report.k_synthesised.shape == report.k_published.shape == report.frequency_hz.shape


def test_characterize_design_writes_the_plots(
    report: DesignReport, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # The report computed once for this module stands in for the CLI's own (the synthesis is slow).
    monkeypatch.setattr("controller.identify.design_report.design_report", lambda spring: report)
    assert cli.main(["--spring", "3", "design", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "gamma" in out
    names = {p.name for p in tmp_path.glob("*.png")}
    assert names == {
        "design_weights_spring3.png",
        "design_k_bode_spring3.png",
        "design_discrete_margins_spring3.png",
    }
    for path in tmp_path.glob("*.png"):
        data = path.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000, path


def test_plots_of_a_given_report(report: DesignReport, tmp_path: Path) -> None:
    paths = write_design_plots(report, tmp_path / "sub")
    assert len(paths) == 3 and all(p.is_file() for p in paths)
