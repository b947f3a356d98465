"""The reduction study and `flexarm reduce`: cases, errors against the reference, files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from flexarm.cli import app
from flexarm.scenario import Scenario
from flexarm.studies.reduction import reduction_study

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def study():
    sc = Scenario.from_toml(EXAMPLES / "seed000_constant_torque_damped.toml")
    return reduction_study(sc, modes=(3,), keep=(1, 2, 3), methods=("RK45",), reference_modes=5,
                           reference_rtol=1e-10, repeats=1, t_end=0.1)


def test_study_cases_and_errors(study):
    labels = [c.label for c in study.cases]
    # k >= N is skipped; per k: TGM and three AIM variants; plus the full TGM(3)
    assert labels == ["TGM(3)", "TGM(1)", "AIM-steady(1 of 3)", "AIM-postprocessed(1 of 3)", "AIM-euler(1 of 3)",
                      "TGM(2)", "AIM-steady(2 of 3)", "AIM-postprocessed(2 of 3)", "AIM-euler(2 of 3)"]
    by = {c.label: c for c in study.cases}
    assert all(c.success for c in study.cases)
    # errors shrink as modes are added, and slaving the fast modes improves the root strain
    assert by["TGM(3)"].strain_rms < by["TGM(2)"].strain_rms < by["TGM(1)"].strain_rms
    assert by["AIM-steady(1 of 3)"].strain_rms < 0.5 * by["TGM(1)"].strain_rms
    assert by["AIM-steady(1 of 3)"].state_dim == by["TGM(1)"].state_dim == 6
    # TGM is a Lagrangian model: its energy balance holds to the integration tolerance
    assert by["TGM(1)"].energy_balance < 1e-5
    assert np.isfinite(by["AIM-steady(1 of 3)"].energy_balance)
    md = study.to_markdown()
    assert md.count("\n| ") == len(study.cases) + 1


def test_compiled_reference_agrees_with_dop853():
    """The compiled Dormand–Prince reference and scipy's DOP853 give the same case errors (undamped arm)."""
    sc = Scenario.from_toml(EXAMPLES / "seed000_constant_torque.toml")
    kw = dict(modes=(2,), keep=(1,), methods=("RK45",), variants=("steady",), reference_modes=4,
              reference_rtol=1e-10, repeats=1, t_end=0.1)
    a = reduction_study(sc, reference_method="DOP853", **kw)
    b = reduction_study(sc, reference_method="RK45-compiled", **kw)
    assert np.max(np.abs(a.reference.y - b.reference.y)) < 1e-8 * np.max(np.abs(a.reference.y))
    for ca, cb in zip(a.cases, b.cases):
        assert ca.label == cb.label
        # errors of ~1e-4 of the range, the references equal to ~1e-9 of it
        assert abs(ca.tip_rms - cb.tip_rms) < 1e-3 * ca.tip_rms
        assert abs(ca.strain_rms - cb.strain_rms) < 1e-3 * ca.strain_rms


def test_reduce_command_writes_table_and_figures(tmp_path):
    res = CliRunner().invoke(app, ["reduce", str(EXAMPLES / "seed000_constant_torque_damped.toml"), "--t-end", "0.05",
                                   "--modes", "2,3", "--keep", "1,2", "--methods", "RK45", "--reference-modes", "4",
                                   "--repeats", "1", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    # k = 2 with N = 2 is no reduction: not run, said before the study and again under its table
    lines = res.output.splitlines()
    note = "not run (k must be < N): k = 2 with N = 2"
    assert lines[0] == note and lines.count(note) == 2
    assert lines.index(note, 1) > max(i for i, ln in enumerate(lines) if ln.startswith("| "))
    stem = tmp_path / "reduction_seed000_constant_torque_damped"
    for suffix in (".md", ".csv", "_tip.png", "_error_cost.png"):
        assert Path(f"{stem}{suffix}").is_file()
    assert Path(f"{stem}_tip.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import csv

    with open(f"{stem}.csv") as fh:  # the CSV's errors are fractions of the range, named so; the table's in %
        rows = list(csv.DictReader(fh))
    assert "tip_rms_fraction" in rows[0] and "tip_rms" not in rows[0]
    table = Path(f"{stem}.md").read_text()
    first = next(ln for ln in table.splitlines() if ln.startswith(f"| {rows[0]['label']} |"))
    assert float(first.split("|")[6]) == pytest.approx(100 * float(rows[0]["tip_rms_fraction"]), rel=1e-2)


@pytest.mark.parametrize("args,match", [
    (["--t-end", "inf"], "--t-end"),
    (["--methods", "Euler"], "--methods"),
    (["--modes", "3", "--keep", "1", "--reference-modes", "2"], "--reference-modes 2 is not allowed; expected more "
                                                                "modes than --modes' largest, 3, and at most 40"),
    (["--reference-modes", "50"], "--reference-modes 50 is not allowed"),
    (["--rtol", "0"], "--rtol 0.0 is not allowed; expected 0 < rtol < 1e-3"),
    (["--modes", "3,5", "--keep", "1,5"], "--keep '1,5' is not allowed: k = 5 is not smaller than the largest"),
    (["--keep", "0"], "--keep"),
    (["--modes", "5,5"], "--modes '5,5' is not allowed: the values repeat; give each once"),
    (["--keep", "1,2,1"], "--keep '1,2,1' is not allowed: the values repeat; give each once"),
    (["--reference-method", "Euler"], "--reference-method"),
])
def test_reduce_command_rejects_bad_options(args, match):
    res = CliRunner().invoke(app, ["reduce", str(EXAMPLES / "seed000_constant_torque.toml"), *args])
    assert res.exit_code == 2
    assert match in res.output and "Traceback" not in res.output


def test_budget_stops_slow_cases_and_reports_them():
    # scipy's RK45 on TGM(5) takes about 46,000 evaluations per simulated second here, 1.4 s of wall time for 1 s on
    # a quick hour of this machine (about 3 times the budget), while the 1-mode models take 0.05 s
    sc = Scenario.from_toml(EXAMPLES / "seed000_constant_torque_damped.toml")
    st = reduction_study(sc, modes=(5,), keep=(1,), methods=("RK45",), variants=("steady",), reference_modes=6,
                         repeats=1, t_end=1.0, budget=0.5)
    full = st.cases[0]
    assert full.label == "TGM(5)" and not full.success and full.message.startswith("stopped after 0.5 s")
    assert full.nfev > 0 and np.isnan(full.tip_rms)
    assert all(c.success for c in st.cases[1:])  # the cheap reduced models finish
    assert "(stopped:" in st.to_markdown()


def test_reduce_refuses_a_rigid_arm_and_a_bad_out_before_any_run(tmp_path):
    rigid = tmp_path / "rigid.toml"
    rigid.write_text('[arm]\n[[arm.links]]\ntype = "rigid"\nlength = 0.3\nmass = 0.5\ncom = 0.15\ninertia = 0.02\n'
                     '[input]\ntorque = ["0.1"]\n[simulation]\nt_end = 0.1\n')
    res = CliRunner().invoke(app, ["reduce", str(rigid), "--out", str(tmp_path)])
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert "the arm has no flexible link" in res.output
    afile = tmp_path / "afile"
    afile.write_text("")
    for out, match in ((afile, "exists and is not a directory"), (afile / "v", "is not a directory")):
        res = CliRunner().invoke(app, ["reduce", str(EXAMPLES / "seed000_constant_torque.toml"), "--out", str(out)])
        assert res.exit_code == 2 and f"--out '{out}'" in res.output and match in res.output
        assert "Traceback" not in res.output and "wrote" not in res.output
