"""docs/tour.ipynb runs: its code cells executed in order as one script, from the repository root."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_tour_notebook_runs_and_its_results_hold(monkeypatch):
    monkeypatch.chdir(ROOT)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = json.loads((ROOT / "docs" / "tour.ipynb").read_text())
    cells = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert all(c["outputs"] == [] for c in cells)  # stored without outputs: what a reader runs
    ns: dict = {}
    for c in cells:
        exec(compile("".join(c["source"]), "tour.ipynb", "exec"), ns)
    assert ns["modes"].frequency_hz[0] == pytest.approx(11.7134, abs=1e-4)
    assert ns["res"].success and ns["res"].t[-1] == pytest.approx(ns["pulse"].simulation.t_end)
    # AIM(1 of 3) is closer to the full model than TGM(1) (seed 000's finding)
    assert ns["errors"]["AIM 1 of 3"] < ns["errors"]["TGM 1 of 3"]
    assert abs(ns["report"].metrics["final_theta_2"] - 0.3) < 1e-3
    fit = ns["fit"]
    lo, hi = fit.ci95[0]
    assert fit.success and abs(fit.values[0] - 24.0) < 0.01 * 24.0 and lo < fit.values[0] < hi
    assert "<table>" in fit._repr_html_() and "link2.EI" in repr(fit)
