"""A stack whose coverage the optimisation over views changed prints like any other."""

from __future__ import annotations

from pathlib import Path

from commands import main
from flatbed_testing import write_flatbed_profile


def test_an_optimised_surface_stack_prints_on_both_kinds_of_printer(tmp_path, capsys, spot_path, tiny_profiles):
    """``--optimise views`` changes where layers print; the ALPS and a flatbed dry run print the
    result, white included, one tile per layer."""
    stack = tmp_path / "optimised"
    assert main(["compute", str(spot_path), "--out", str(stack), "--layers", "4", "--resolution", "40",
                 "--tile", str(tiny_profiles[1]), "--optimise", "views", "--quiet"]) == 0
    flatbed = write_flatbed_profile(tmp_path / "printers", mode="under", timeout=5.0)
    for printer in (tiny_profiles[0], flatbed):
        jobs = tmp_path / f"jobs-{Path(printer).stem}"
        code = main(["print", str(stack), "--printer", str(printer), "--tile", str(tiny_profiles[1]),
                     "--dry-run", "--yes", "--jobs-dir", str(jobs)])
        out = capsys.readouterr()
        assert code == 0, out.err
        assert "all 4 tiles finished: 4 printed" in out.out + out.err
