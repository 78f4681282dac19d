from __future__ import annotations

from pathlib import Path

import pytest

from controller.identify import reproduce
from controller.identify.cli import main


def test_characterize_backlash_and_spring_store_a_calibration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--quiet", "backlash"]) == 0
    assert "backlash ±" in capsys.readouterr().out
    args = ["--quiet", "--spring", "2", "spring", "--dwell-s", "0.2", "--calibration-dir", str(tmp_path)]
    assert main(args) == 0
    assert (tmp_path / "spring-2.json").exists()


def test_characterize_refuses_a_bad_option() -> None:
    with pytest.raises(SystemExit):
        main(["--spring", "4", "backlash"])


def test_reproduce_table_and_readme_markers(tmp_path: Path) -> None:
    result = reproduce._job_tracking(True)
    (row,) = result.rows
    assert row.paper_value == reproduce.PAPER_RMS_HELD_NM
    assert 0.0 < row.genu_value < 1.0
    table = reproduce.markdown_table(result.rows)
    assert table.count("\n") == 3 and "Fig. 19a" in table
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n{reproduce.README_START}\nold\n{reproduce.README_END}\ntail\n")
    reproduce.update_readme(readme, table)
    text = readme.read_text()
    assert "old" not in text and "Fig. 19a" in text and text.endswith("tail\n")
    paths = reproduce.write_plots(result.plots, tmp_path)
    assert paths and all(p.stat().st_size > 1000 for p in paths)
    reproduce.write_csv(result.rows, tmp_path / "t.csv")
    assert "Fig. 19a" in (tmp_path / "t.csv").read_text()
