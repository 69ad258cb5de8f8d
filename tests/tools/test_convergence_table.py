"""tools/convergence_table.py: the table of several `regolith converge` folders reads each
quantity's values, order, Richardson value, GCI and checks from convergence.json, in the
units of the table (kN, kN·m, cm)."""

from __future__ import annotations

import importlib.util
import json
import sys

import pytest

from regolith_sim.study.convergence import grid_convergence
from regolith_sim.study.converge import DEFAULT_QUANTITIES

from conftest import ROOT  # noqa: E402

_PATH = ROOT / "tools" / "convergence_table.py"
_spec = importlib.util.spec_from_file_location("convergence_table", _PATH)
ct = importlib.util.module_from_spec(_spec)
sys.modules["convergence_table"] = ct
_spec.loader.exec_module(ct)


def _folder(tmp_path, name, h, pen, axial):
    labels = {k: DEFAULT_QUANTITIES[k][0] for k in ("penetration", "axial")}
    q = {labels["penetration"]: grid_convergence(h, pen, name=labels["penetration"], unit="m").as_dict(),
         labels["axial"]: grid_convergence(h, axial, name=labels["axial"], unit="N").as_dict()}
    checks = [dict(label="gap 5 cm (2h + 1 cm) vs 1 cm", quantity=labels["penetration"], unit="m", base=pen[-1],
                   variant=pen[-1] * 1.01, rel_change=0.01, tolerance=0.02, within=True)]
    d = tmp_path / name
    d.mkdir()
    (d / "convergence.json").write_text(json.dumps({"case": name, "quantities": q, "checks": checks}))
    return d


def test_rows_and_markdown_in_table_units(tmp_path):
    h = [0.1, 0.05, 0.025]
    # a second-order ladder towards 6.0 cm: 6 - 4 h^2 (m) -> Richardson value 6.0 cm
    pen = [0.06 - 4.0 * x**2 for x in h]
    d = _folder(tmp_path, "case_07", h, pen, [4181.0, 3422.0, 3382.0])
    rs = ct.rows([ct.load(d)], ["axial", "penetration", "rebound"])
    assert [r["quantity"] for r in rs] == ["axial", "penetration"]  # rebound is not in the file
    p = rs[1]
    assert p["unit"] == "cm" and p["order"] == pytest.approx(2.0, abs=1e-9)
    assert p["richardson"] == pytest.approx(6.0, rel=1e-9)
    assert p["values"][0] == pytest.approx(100 * pen[2], rel=1e-12)  # the finest level first
    assert p["gap_pct"] == pytest.approx(1.0) and p["cfl_pct"] is None
    assert rs[0]["unit"] == "kN" and rs[0]["values"][0] == pytest.approx(3.382)
    md = ct.markdown(rs).splitlines()
    assert md[0].startswith("| case | quantity | h = 100 mm | h = 50 mm | h = 25 mm |")
    assert md[3].startswith("| case_07 | penetration [cm] | 2 | 5 | 5.75 | 2 | 6 | 5.43 % | +1.00 % | – |")


def test_a_folder_without_convergence_json_is_one_line(tmp_path):
    with pytest.raises(SystemExit, match="no convergence.json"):
        ct.load(tmp_path)
