"""Files are written atomically: an error or interrupt leaves the previous file and no debris."""

from __future__ import annotations

import os

import numpy as np
import pytest
import xarray as xr

from flexarm import Arm, FlexibleLink, Model, simulate
from flexarm.io import atomic_path, write_csv, write_netcdf


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_failed_write_keeps_the_old_file(tmp_path, exc):
    target = tmp_path / "results.csv"
    target.write_text("old\n")
    with pytest.raises(exc):
        with atomic_path(target) as tmp:
            tmp.write_text("half-written")
            raise exc()
    assert target.read_text() == "old\n"
    assert sorted(os.listdir(tmp_path)) == ["results.csv"]


def test_csv_and_netcdf_round_trip(tmp_path):
    arm = Arm(links=(FlexibleLink(length=0.3, mass_per_length=0.5, EI=20.0, modes=2, tip_mass=0.1),))
    res = simulate(Model(arm), (0, 0.05), [0.05], method="RK45", t_eval=np.linspace(0, 0.05, 11))
    write_csv(res, tmp_path / "r.csv")
    write_netcdf(res, tmp_path / "r.nc", scenario_toml="[arm]")
    header = (tmp_path / "r.csv").read_text().splitlines()[0].split(",")
    assert header == ["t", "theta_1", "omega_1", "tau_1", "w_tip_1", "e_1_1", "e_1_2"]
    ds = xr.open_dataset(tmp_path / "r.nc", engine="scipy")
    np.testing.assert_allclose(ds["w_tip_1"].values, res.tip_deflection(1))
    assert ds["theta_1"].attrs["units"] == "rad" and ds.attrs["scenario_toml"] == "[arm]"
    ds.close()
