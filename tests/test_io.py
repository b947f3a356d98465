"""Files are written atomically: an error or interrupt leaves the previous file and no debris."""

from __future__ import annotations

import json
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
    assert header[:7] == ["t", "theta_1", "omega_1", "tau_1", "w_tip_1", "e_1_1", "e_1_2"]  # the names users know
    assert header[7:] == ["x_tip_1", "y_tip_1", "M_root_1", "energy_kinetic", "energy_elastic", "energy_gravity",
                          "energy_total", "work_in", "dissipated"]
    data = np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, header.index("w_tip_1")], res.tip_deflection(1), rtol=1e-11, atol=1e-16)
    record = json.loads((tmp_path / "r.csv.json").read_text())
    assert record["success"] is True and record["columns"]["M_root_1"]["unit"] == "N m"
    assert set(record["columns"]) == set(header)
    ds = xr.open_dataset(tmp_path / "r.nc", engine="scipy")
    np.testing.assert_allclose(ds["w_tip_1"].values, res.tip_deflection(1))
    assert ds["theta_1"].attrs["units"] == "rad" and ds.attrs["scenario_toml"] == "[arm]"
    assert all("units" in ds[name].attrs for name in header[1:])
    assert list(ds["state"].values) == ["theta_1", "e_1_1", "e_1_2", "omega_1", "edot_1_1", "edot_1_2"]
    np.testing.assert_array_equal(ds["y"].values, res.y.T)
    ds.close()


def test_output_paths_are_refused_before_the_run_with_their_option_named(tmp_path):
    from flexarm.io import check_output_path

    (tmp_path / "side.csv.json").mkdir()  # the CSV's run record would be written there
    with pytest.raises(ValueError, match=r"--csv '.*side\.csv': its run record '.*side\.csv\.json' exists and is a "
                                         r"directory"):
        check_output_path(tmp_path / "side.csv", "csv", "--csv", record=True)
    assert check_output_path(tmp_path / "side.csv", "csv", "--out")  # (a CSV without a run record: plan's)
    (tmp_path / "a.csv").mkdir()
    with pytest.raises(ValueError, match=r"--csv '.*a\.csv': exists and is a directory"):
        check_output_path(tmp_path / "a.csv", "csv", "--csv")
    with pytest.raises(ValueError, match=r"--csv '.*run\.txt': the extension must be \.csv"):
        check_output_path(tmp_path / "run.txt", "csv", "--csv")
    assert check_output_path(tmp_path / "run.csv", "csv", "--csv") == tmp_path / "run.csv"
