"""Identification against a log of the Exudyn finite-element peer with the rig's own sensors: quantized encoders and
strain gauges (a file of its own, so that this Exudyn log and test_measurements.py's are made side by side)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from flexarm.measurements import identify, parse_parameters, read_log, scenario_with
from flexarm.scenario import Scenario
from test_measurements import EXAMPLES, TRUTH, _write_log

#: the order of the peer's step error on these pulse logs (the torque's step at 0.5 s makes it first order)
PEER_STEP_ORDER = 1


def rig(modes: int = 6) -> Scenario:
    """examples/seed000_rig.toml with ``modes`` modes on its flexible link."""
    sc = Scenario.from_toml(EXAMPLES / "seed000_rig.toml")
    return dataclasses.replace(sc, arm=sc.arm.replace(links=(sc.arm.links[0],
                                                             dataclasses.replace(sc.arm.links[1], modes=modes))))


def rig_truth():
    """(the rig at the known parameters TRUTH, the gauges' positions on link 2): the peer runs' scenario."""
    sc = rig()
    truth = scenario_with(sc, parse_parameters(list(TRUTH), sc.arm), list(TRUTH.values()))
    return truth, {2: [s.x for s in sc.sensors if s.type == "strain"]}


@pytest.fixture(scope="module")
def peer_rig_log(tmp_path_factory):
    """The rig of examples/seed000_rig.toml in Exudyn (ANCF, 32 elements, steps 1.25e-4 and 6.25e-5 s extrapolated
    to 0) at known parameters: 4096-count encoders zeroed at t = 0 with their count grids at random phases, and
    three strain gauges (the cable's curvature) with 0.2 µε white noise. The two Exudyn runs are read from
    tests/data (``make_peer_runs.py``, case ``seed000_rig_truth``)."""
    pytest.importorskip("exudyn")
    from flexarm.validation.exudyn_peer import richardson

    sys.path.insert(0, str(Path(__file__).resolve().parent / "data"))
    from make_peer_runs import stored

    tmp = tmp_path_factory.mktemp("peer_rig")
    sc = rig()
    t = sc.simulation.t_eval()
    gauges = {s.name: s.x for s in sc.sensors if s.type == "strain"}
    runs = stored("seed000_rig_truth")
    np.testing.assert_array_equal(runs[0].t, t)
    peer = richardson(*runs, order=PEER_STEP_ORDER)
    h = 2 * np.pi / 4096
    rng = np.random.default_rng(11)
    cols = {}
    for k, name in enumerate(("enc1", "enc2")):
        v = rng.uniform(-0.5, 0.5)
        cols[name] = h * (np.round(peer.theta[k] / h + v) - np.round(v))
    for name, x in gauges.items():
        cols[name] = peer.strain(2, x, 0.0075) + rng.normal(0.0, 0.2e-6, t.size)
    return sc, _write_log(tmp / "peer_rig.csv", peer.t, cols)


def test_intervals_hold_the_truth_on_an_independent_codes_quantized_log(peer_rig_log):
    """Quantized encoders and strain gauges from the finite-element peer, the flexarm model at 6 modes: every 95 %
    interval holds the truth, and the model explains every sensor."""
    sc, path = peer_rig_log
    res = identify(sc, read_log(path), list(TRUTH))
    assert res.success
    for p, v, (lo, hi) in zip(res.parameters, res.values, res.ci95):
        assert lo <= TRUTH[p.name] <= hi, (p.name, lo, TRUTH[p.name], hi)
    assert not [w for w in res.warnings if "does not explain" in w]
