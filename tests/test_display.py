"""flexarm in a notebook: short reprs, HTML tables with the objects' own values, a result's figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexarm import AIM, Arm, Model, simulate
from flexarm.analysis import linearize

ROOT = Path(__file__).resolve().parents[1]
ARM = Arm.from_toml(ROOT / "examples" / "seed000_rigid_flexible.toml")


def test_arm_and_models_show_their_links_and_modes():
    assert repr(ARM).startswith("Arm(2 links: rigid L = 0.33 m") and "EI = 26.055 N m²" in repr(ARM)
    html = ARM._repr_html_()
    assert "<table>" in html and "26.055" in html and "flexible" in html
    model = Model(ARM.with_modes(3))
    aim = AIM(1).reduce(model)
    f = model.flexible[0].modes.frequency_hz
    assert f[0] == pytest.approx(11.7134, abs=1e-4)  # the clamped-mass link of seed 000 (docs/modes.md)
    for m in (model, aim):
        assert repr(m).startswith(f"<{type(m).__name__} ") and f"n_state = {m.n_state}" in repr(m)
        assert "11.71" in m._repr_html_() and "202.97" in m._repr_html_()
    assert "steady" in aim._repr_html_()


def test_a_result_shows_its_outputs_with_units_and_ranges():
    model = Model(ARM.with_modes(2))
    res = simulate(model, (0.0, 0.2), [0.2, 0.1], t_eval=np.linspace(0, 0.2, 21))
    assert "21 outputs" in repr(res) and "success" in repr(res)
    html = res._repr_html_()
    w = res.outputs["w_tip_2"]
    assert "<td style='text-align:left'>w_tip_2</td><td style='text-align:left'>m</td>" in html
    assert f"{w.min():.6g}" in html and f"{w.max():.6g}" in html
    fig = res.plot()
    axes = fig.axes
    assert [a.get_ylabel() for a in axes] == ["rad", "m"]  # θ₁, θ₂ share the rad panel; w_tip_2 in m
    line = axes[1].get_lines()[0]
    assert np.array_equal(line.get_ydata(), w) and line.get_label() == "w_tip_2"
    with pytest.raises(ValueError, match="'nope' is not an output"):
        res.plot(["nope"])


def test_a_linear_model_shows_its_modes():
    lm = linearize(Model(ARM.with_modes(3)), [0.0, 0.0], joints="clamped")
    assert "11.71" in repr(lm) and "joints clamped" in repr(lm)
    html = lm._repr_html_()
    assert f"{lm.frequencies_hz[1]:.6g}" in html and "damping ratio" in html


def test_a_result_animates_inline():
    model = Model(ARM.with_modes(2))
    res = simulate(model, (0.0, 0.2), [0.2, 0.1], t_eval=np.linspace(0, 0.2, 21))
    anim = res.animate(max_frames=5)
    assert anim.n_frames == 5
    html = anim._repr_html_()
    assert "<script" in html and "animation" in html.lower()
    assert "deflection ×" in anim.figure.axes[0].get_title()
