"""Tests for flexarm.inputs.torques (torque laws and prescribed motion)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm.inputs.torques import (
    ExpressionTorque,
    InputError,
    PDController,
    PrescribedMotion,
    TabulatedTorque,
    TorqueLaw,
    ZeroTorque,
    input_from_dict,
)

Z2 = np.zeros(2)


def write(path, text):
    path.write_text(text)
    return path


# --------------------------------------------------------------------------
# Expression torques
# --------------------------------------------------------------------------


def test_expression_torque_values():
    law = input_from_dict({"torque": [0.412, "0.412*step(5 - t)"]}, 2)
    assert isinstance(law, ExpressionTorque) and isinstance(law, TorqueLaw)
    assert law.n == 2
    tau = law.torque(4.0, Z2, Z2)
    assert tau.dtype == float and tau.shape == (2,)
    np.testing.assert_array_equal(tau, [0.412, 0.412])
    np.testing.assert_array_equal(law.torque(5.0, Z2, Z2), [0.412, 0.412])
    np.testing.assert_array_equal(law.torque(5.5, Z2, Z2), [0.412, 0.0])


def test_expression_torque_constant_and_time_varying():
    law = ExpressionTorque(["sin(t)", 2, -1.5])
    np.testing.assert_allclose(law.torque(0.3, np.zeros(3), np.zeros(3)), [math.sin(0.3), 2.0, -1.5])
    const = ExpressionTorque([1, 2.5])
    a = const.torque(0.0, Z2, Z2)
    a[0] = 99.0  # returned arrays must not alias internal state
    np.testing.assert_array_equal(const.torque(1.0, Z2, Z2), [1.0, 2.5])


def test_zero_torque():
    law = input_from_dict({}, 3)
    assert isinstance(law, ZeroTorque) and isinstance(law, TorqueLaw)
    np.testing.assert_array_equal(law.torque(1.0, np.ones(3), np.ones(3)), np.zeros(3))
    with pytest.raises(InputError, match="n: must be >= 1"):
        ZeroTorque(0)


# --------------------------------------------------------------------------
# Tabulated torques
# --------------------------------------------------------------------------


TAB_T = [0.0, 1.0, 3.0]
TAB_V = [[0.0, 10.0], [2.0, 20.0], [6.0, 0.0]]


@pytest.mark.parametrize(
    ("t", "expected"),
    [
        (0.0, [0.0, 10.0]),
        (0.5, [1.0, 15.0]),
        (1.0, [2.0, 20.0]),
        (2.0, [4.0, 10.0]),
        (2.5, [5.0, 5.0]),
        (3.0, [6.0, 0.0]),
        (-1.0, [0.0, 10.0]),  # held before the table
        (10.0, [6.0, 0.0]),  # held after the table
    ],
)
def test_tabulated_interpolation_and_hold(t, expected):
    law = TabulatedTorque(TAB_T, TAB_V)
    assert law.n == 2 and isinstance(law, TorqueLaw)
    np.testing.assert_allclose(law.torque(t, Z2, Z2), expected, rtol=1e-15, atol=1e-15)


def test_tabulated_matches_numpy_interp():
    t = np.linspace(0, 2, 9)
    v = np.column_stack([np.sin(t), t**2])
    law = TabulatedTorque(t, v)
    for tq in np.linspace(-0.5, 2.5, 31):
        ref = [np.interp(tq, t, v[:, 0]), np.interp(tq, t, v[:, 1])]
        np.testing.assert_allclose(law.torque(tq, Z2, Z2), ref, rtol=1e-14, atol=1e-14)


def test_tabulated_step_replays_piecewise_constant(tmp_path):
    """A time given twice is a step: the torque is piecewise constant, right-continuous, in Python and compiled."""
    from flexarm.inputs.laws import compile_law, stack_size, torque

    write(tmp_path / "steps.csv", "t, tau_1\n0, 1\n0.5, 1\n0.5, -2\n1.5, -2\n1.5, 0\n")
    law = input_from_dict({"table": "steps.csv"}, 1, base_dir=tmp_path)
    data = compile_law(law, 1)
    z, out = np.zeros(1), np.zeros(1)
    for t, want in ((0.0, 1.0), (0.3, 1.0), (0.5 - 1e-12, 1.0), (0.5, -2.0), (1.0, -2.0), (1.5, 0.0), (9.0, 0.0)):
        torque(t, z, z, data, np.zeros(stack_size(data)), out)
        assert law.torque(t, z, z)[0] == want and out[0] == want, t


def test_tabulated_one_joint_1d_values():
    law = TabulatedTorque([0, 2], [1, 3])
    assert law.n == 1
    np.testing.assert_allclose(law.torque(1.0, np.zeros(1), np.zeros(1)), [2.0])


@pytest.mark.parametrize(
    ("t", "values", "fragment"),
    [
        ([0.0, 1.0, 1.0, 1.0], [[1], [2], [3], [4]], "table.t: times must not decrease, and a time may repeat only "
                                                     "once (a step), not in the first two rows, got t[3] = 1 after t[2] = 1"),
        ([0.0, 0.0, 1.0], [[1], [2], [3]], "got t[1] = 0 after t[0] = 0"),
        ([0.0, 2.0, 1.0], [[1], [2], [3]], "must not decrease"),
        ([0.0, np.nan], [[1], [2]], "table.t: times must be finite"),
        ([0.0, np.inf], [[1], [2]], "table.t: times must be finite"),
        ([0.0], [[1]], "at least 2 rows"),
        ([0.0, 1.0], [[1], [2], [3]], "table.values: expected shape (2, n_joints)"),
        ([0.0, 1.0], [[1], [np.nan]], "table.values: values must be finite"),
        ([[0.0, 1.0]], [[1], [2]], "table.t: expected a 1-D array"),
        (["a", "b"], [[1], [2]], "table.t: expected real numbers"),
        ([0.0, 1.0], [[True], [False]], "table.values: expected real numbers"),
    ],
)
def test_tabulated_validation(t, values, fragment):
    with pytest.raises(InputError) as info:
        TabulatedTorque(t, values)
    assert fragment in str(info.value)


def test_tabulated_from_csv_and_input_from_dict(tmp_path):
    write(
        tmp_path / "tau.csv",
        "# joint torques\nt, tau_1, tau_2\n0, 0, 10\n\n1, 2, 20\n3, 6, 0\n",
    )
    law = TabulatedTorque.from_csv(tmp_path / "tau.csv")
    np.testing.assert_allclose(law.torque(2.0, Z2, Z2), [4.0, 10.0])
    via = input_from_dict({"table": "tau.csv"}, 2, base_dir=tmp_path)
    assert isinstance(via, TabulatedTorque)
    np.testing.assert_allclose(via.torque(0.5, Z2, Z2), [1.0, 15.0])
    # absolute path, no base_dir
    via = input_from_dict({"table": str(tmp_path / "tau.csv")}, 2)
    np.testing.assert_allclose(via.torque(10.0, Z2, Z2), [6.0, 0.0])


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("time,tau_1,tau_2\n0,1,2\n1,2,3\n", "line 1: header must be 't, tau_1, ..., tau_n'"),
        ("t,tau_2,tau_1\n0,1,2\n1,2,3\n", "header must be"),
        ("t\n0\n1\n", "header must be"),
        ("t,tau_1,tau_2\n0,1,2\n1,2\n", "line 3: expected 3 values, got 2"),
        ("t,tau_1,tau_2\n0,1,2\n1,x,3\n", "line 3, column 'tau_1': cannot read 'x' as a number"),
        ("t,tau_1,tau_2\n0,1,2\n1,nan,3\n", "line 3, column 'tau_1': value 'nan' is not finite"),
        ("t,tau_1,tau_2\n0,1,2\n0,2,3\n", "line 3: t = 0 does not increase"),
        ("t,tau_1,tau_2\n0,1,2\n1,2,3\n1,3,4\n1,4,5\n", "line 5: t = 1 does not increase"),
        ("t,tau_1,tau_2\n0,1,2\n1,2,3\n0.5,3,4\n", "line 4: t = 0.5 does not increase"),
        ("t,tau_1,tau_2\n0,1,2\n", "needs at least 2 data rows, got 1"),
        ("", "is empty"),
        ("# only a comment\n\n", "is empty"),
        ("t,tau_1\n0,1\n1,2\n", "has 1 torque columns but the arm has 2 joints"),
        ("t,tau_1,tau_2,tau_3\n0,1,2,3\n1,2,3,4\n", "has 3 torque columns but the arm has 2 joints"),
    ],
)
def test_table_file_errors(tmp_path, text, fragment):
    write(tmp_path / "bad.csv", text)
    with pytest.raises(InputError) as info:
        input_from_dict({"table": "bad.csv"}, 2, base_dir=tmp_path)
    msg = str(info.value)
    assert msg.startswith("input.table: ")
    assert fragment in msg
    assert "\n" not in msg


def test_table_file_missing(tmp_path):
    with pytest.raises(InputError, match=r"input.table: cannot read table file .*nope.csv"):
        input_from_dict({"table": "nope.csv"}, 2, base_dir=tmp_path)


# --------------------------------------------------------------------------
# PD controller
# --------------------------------------------------------------------------


def test_pd_torque_values():
    law = input_from_dict(
        {"pd": {"target": [0.5, "sin(t)"], "kp": [10.0, 20.0], "kd": 2.0, "feedforward": [1, "t"]}}, 2
    )
    assert isinstance(law, PDController) and isinstance(law, TorqueLaw)
    theta = np.array([0.1, 0.2])
    omega = np.array([0.3, -0.4])
    tau = law.torque(1.0, theta, omega)
    expected = [10 * (0.5 - 0.1) - 2 * 0.3 + 1, 20 * (math.sin(1.0) - 0.2) - 2 * (-0.4) + 1.0]
    np.testing.assert_allclose(tau, expected, rtol=1e-14)


def test_pd_scalar_gains_no_feedforward():
    law = PDController([1.0, -1.0], kp=4, kd=0.5)
    np.testing.assert_array_equal(law.kp, [4.0, 4.0])
    np.testing.assert_array_equal(law.kd, [0.5, 0.5])
    tau = law.torque(0.0, np.array([0.0, 0.0]), np.array([2.0, 0.0]))
    np.testing.assert_allclose(tau, [4 * 1 - 0.5 * 2, -4.0])
    # at the target and at rest: no torque
    np.testing.assert_allclose(law.torque(3.0, np.array([1.0, -1.0]), Z2), [0.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        law.torque(0.0, np.zeros(3), np.zeros(3))


# --------------------------------------------------------------------------
# Prescribed motion
# --------------------------------------------------------------------------


def test_prescribed_from_expressions():
    m = input_from_dict({"prescribed": {"theta": ["1*sin(2*pi*t/1)", "1*sin(2*pi*t/0.5)"]}}, 2)
    assert isinstance(m, PrescribedMotion) and m.n == 2 and m.t_span is None
    t = np.linspace(0, 2, 51)
    w = np.array([2 * np.pi, 4 * np.pi])[:, None]
    th, om, al = m.theta(t), m.omega(t), m.alpha(t)
    assert th.shape == om.shape == al.shape == (2, 51)
    np.testing.assert_allclose(th, np.sin(w * t), atol=1e-14)
    np.testing.assert_allclose(om, w * np.cos(w * t), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(al, -(w**2) * np.sin(w * t), rtol=1e-12, atol=1e-10)
    # scalar time gives (n,)
    assert m.theta(0.1).shape == (2,)
    np.testing.assert_allclose(m.alpha(0.1), -(w[:, 0] ** 2) * np.sin(w[:, 0] * 0.1), rtol=1e-12)


def test_prescribed_constant_expression():
    m = PrescribedMotion([0.3, "0.5*t^2"])
    np.testing.assert_allclose(m.theta(2.0), [0.3, 2.0])
    np.testing.assert_allclose(m.omega(2.0), [0.0, 2.0])
    np.testing.assert_allclose(m.alpha(np.array([0.0, 1.0])), [[0.0, 0.0], [1.0, 1.0]])


def test_inverse_dynamics_reads_a_prescribed_motion_from_its_compiled_program():
    """θ, ω and α of a motion of expressions, from one call of the compiled program inverse dynamics runs, equal the
    closed forms (and the Python evaluation) to round-off; a table keeps its spline."""
    from flexarm.simulation.inverse import _trajectory

    m = PrescribedMotion(["0.4*sin(3*t) + 0.1*t^2", "0.2*exp(-t)*cos(5*t)"])
    traj = _trajectory(m, 2)
    for t in (0.0, 0.37, 1.9):
        th, om, al = traj(t)
        e = np.exp(-t)
        np.testing.assert_allclose(th, [0.4 * np.sin(3 * t) + 0.1 * t**2, 0.2 * e * np.cos(5 * t)], rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(om, [1.2 * np.cos(3 * t) + 0.2 * t, -0.2 * e * (np.cos(5 * t) + 5 * np.sin(5 * t))],
                                   rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(al, [-3.6 * np.sin(3 * t) + 0.2, 0.2 * e * (-24 * np.cos(5 * t) + 10 * np.sin(5 * t))],
                                   rtol=1e-12, atol=1e-14)
        for got, own in zip((th, om, al), (m.theta(t), m.omega(t), m.alpha(t))):
            np.testing.assert_allclose(got, own, rtol=1e-14, atol=1e-15)
    table = PrescribedMotion(table_t=[0.0, 1.0, 2.0], table_theta=[[0.0], [1.0], [0.5]])
    assert table.expressions() is None
    np.testing.assert_array_equal(_trajectory(table, 1)(0.5)[0], table.theta(0.5))


def test_prescribed_from_table_spline_derivatives():
    t = np.linspace(0, 2 * np.pi, 401)
    m = PrescribedMotion(table_t=t, table_theta=np.column_stack([np.sin(t), 2 * np.sin(t)]))
    assert m.n == 2 and m.t_span == (0.0, 2 * np.pi)
    tq = np.linspace(0, 2 * np.pi, 997)
    np.testing.assert_allclose(m.theta(tq)[0], np.sin(tq), atol=1e-6)
    np.testing.assert_allclose(m.omega(tq)[0], np.cos(tq), atol=1e-4)
    np.testing.assert_allclose(m.omega(tq)[1], 2 * np.cos(tq), atol=2e-4)
    np.testing.assert_allclose(m.alpha(tq)[0], -np.sin(tq), atol=1e-2)
    assert m.theta(1.0).shape == (2,)
    # held outside the table
    np.testing.assert_allclose(m.theta(-1.0), m.theta(0.0))
    np.testing.assert_allclose(m.theta(10.0), m.theta(2 * np.pi))
    np.testing.assert_array_equal(m.omega(np.array([-1.0, 10.0])), np.zeros((2, 2)))
    np.testing.assert_array_equal(m.alpha(10.0), [0.0, 0.0])


def test_prescribed_table_from_csv(tmp_path):
    t = np.linspace(0, 1, 201)
    rows = "\n".join(f"{float(a)!r},{math.sin(a)!r}" for a in t)
    write(tmp_path / "theta.csv", "t,theta_1\n" + rows + "\n")
    m = input_from_dict({"prescribed": {"table": "theta.csv"}}, 1, base_dir=tmp_path)
    assert isinstance(m, PrescribedMotion) and m.n == 1
    tq = np.linspace(0.1, 0.9, 17)
    np.testing.assert_allclose(m.omega(tq)[0], np.cos(tq), atol=1e-4)
    with pytest.raises(InputError, match=r"input.prescribed.table: .* has 1 angle columns but the arm has 2 joints"):
        input_from_dict({"prescribed": {"table": "theta.csv"}}, 2, base_dir=tmp_path)
    write(tmp_path / "tau_header.csv", "t,tau_1\n0,0\n1,1\n")
    with pytest.raises(InputError, match=r"input.prescribed.table: .*header must be 't, theta_1, ..., theta_n'"):
        input_from_dict({"prescribed": {"table": "tau_header.csv"}}, 1, base_dir=tmp_path)


def test_prescribed_constructor_errors():
    with pytest.raises(InputError, match="not both"):
        PrescribedMotion(["t"], table_t=[0, 1], table_theta=[0, 1])
    with pytest.raises(InputError, match="give theta expressions or a table"):
        PrescribedMotion()
    with pytest.raises(InputError, match="table_theta is missing"):
        PrescribedMotion(table_t=[0, 1])
    with pytest.raises(InputError, match="prescribed.t: times must be strictly increasing"):
        PrescribedMotion(table_t=[0, 1, 0.5], table_theta=[0, 1, 2])


# --------------------------------------------------------------------------
# input_from_dict error paths
# --------------------------------------------------------------------------

ERROR_CASES = [
    # top level
    ([1, 2], "input: expected a table, got list"),
    ({"torqe": [1, 2]}, "input: unknown key 'torqe' (did you mean 'torque'?); allowed: torque, table, pd, prescribed"),
    ({"torque": [1, 2], "pd": {}}, "input: give only one of torque, table, pd, prescribed; got 'torque' and 'pd'"),
    ({"table": "a.csv", "prescribed": {}}, "got 'table' and 'prescribed'"),
    # torque
    ({"torque": 0.4}, "input.torque: expected a list of 2 entries (one per joint), got float 0.4"),
    ({"torque": "t"}, "input.torque: expected a list"),
    ({"torque": [1]}, "input.torque: expected 2 entries (one per joint), got 1"),
    ({"torque": [1, 2, 3]}, "input.torque: expected 2 entries (one per joint), got 3"),
    ({"torque": [True, 1]}, "input.torque[0] (joint 1): expected a number or an expression string of t, got bool"),
    ({"torque": [1, None]}, "input.torque[1] (joint 2): expected a number or an expression string of t, got NoneType"),
    ({"torque": [1, float("nan")]}, "input.torque[1] (joint 2): must be a finite number, got nan"),
    ({"torque": [float("-inf"), 1]}, "input.torque[0] (joint 1): must be a finite number, got -inf"),
    ({"torque": [1, "0.4*stp(t)"]}, "input.torque[1] (joint 2): expression '0.4*stp(t)': unknown function 'stp'"),
    ({"torque": [1, "__import__('os')"]}, "input.torque[1] (joint 2): expression"),
    ({"torque": [1, ""]}, "input.torque[1] (joint 2): expression '': empty expression"),
    # table
    ({"table": 3}, "input.table: expected a path to a CSV file, got int 3"),
    ({"table": ""}, "input.table: expected a path to a CSV file"),
    ({"table": ["a.csv"]}, "input.table: expected a path to a CSV file, got list"),
    # pd
    ({"pd": [1, 2]}, "input.pd: expected a table, got list"),
    ({"pd": {"target": [0, 0], "kp": 1, "kd": 1, "ki": 1}}, "input.pd: unknown key 'ki'; allowed: target, kp, kd, feedforward"),
    ({"pd": {"kp": 1, "kd": 1}}, "input.pd: missing required key 'target'"),
    ({"pd": {"target": [0, 0], "kd": 1}}, "input.pd: missing required key 'kp'"),
    ({"pd": {"target": [0, 0], "kp": 1}}, "input.pd: missing required key 'kd'"),
    ({"pd": {"target": [0], "kp": 1, "kd": 1}}, "input.pd.target: expected 2 entries (one per joint), got 1"),
    ({"pd": {"target": [0, "sin(t"], "kp": 1, "kd": 1}}, "input.pd.target[1] (joint 2): expression 'sin(t': missing ')'"),
    ({"pd": {"target": [0, 0], "kp": -1, "kd": 1}}, "input.pd.kp: must be >= 0, got -1"),
    ({"pd": {"target": [0, 0], "kp": 1, "kd": -0.5}}, "input.pd.kd: must be >= 0, got -0.5"),
    ({"pd": {"target": [0, 0], "kp": [1, -2], "kd": 1}}, "input.pd.kp[1] (joint 2): must be >= 0, got -2"),
    ({"pd": {"target": [0, 0], "kp": [1, 2, 3], "kd": 1}}, "input.pd.kp: expected 2 gains (one per joint), got 3"),
    ({"pd": {"target": [0, 0], "kp": True, "kd": 1}}, "input.pd.kp: expected a number, got bool True"),
    ({"pd": {"target": [0, 0], "kp": "10", "kd": 1}}, "input.pd.kp: expected a number, got str '10'"),
    ({"pd": {"target": [0, 0], "kp": float("nan"), "kd": 1}}, "input.pd.kp: must be a finite number, got nan"),
    ({"pd": {"target": [0, 0], "kp": 1, "kd": [1, float("inf")]}}, "input.pd.kd[1] (joint 2): must be a finite number"),
    ({"pd": {"target": [0, 0], "kp": 1, "kd": 1, "feedforward": [0]}}, "input.pd.feedforward: expected 2 entries"),
    ({"pd": {"target": [0, 0], "kp": 1, "kd": 1, "feedforward": [0, "x"]}}, "input.pd.feedforward[1] (joint 2): expression 'x': unknown name 'x'"),
    # prescribed
    ({"prescribed": ["t", "t"]}, "input.prescribed: expected a table, got list"),
    ({"prescribed": {}}, "input.prescribed: expected a 'theta' list or a 'table' file"),
    ({"prescribed": {"theta": ["t", "t"], "omega": [1, 1]}}, "input.prescribed: unknown key 'omega'; allowed: theta, table"),
    ({"prescribed": {"theta": ["t", "t"], "table": "a.csv"}}, "input.prescribed: give either 'theta' or 'table', not both"),
    ({"prescribed": {"theta": ["t"]}}, "input.prescribed.theta: expected 2 entries (one per joint), got 1"),
    ({"prescribed": {"theta": ["t", "t +"]}}, "input.prescribed.theta[1] (joint 2): expression 't +'"),
    ({"prescribed": {"theta": ["t", False]}}, "input.prescribed.theta[1] (joint 2): expected a number or an expression string"),
    ({"prescribed": {"table": 5}}, "input.prescribed.table: expected a path to a CSV file, got int 5"),
]


@pytest.mark.parametrize(("data", "fragment"), ERROR_CASES)
def test_input_from_dict_errors(data, fragment):
    with pytest.raises(InputError) as info:
        input_from_dict(data, 2)
    msg = str(info.value)
    assert fragment in msg
    assert "\n" not in msg
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize("n_joints", [0, -1, True, 2.0, "2"])
def test_input_from_dict_bad_joint_count(n_joints):
    with pytest.raises(InputError, match="n_joints"):
        input_from_dict({}, n_joints)


def test_direct_constructors_validate():
    with pytest.raises(InputError, match=r"torque\[0\] \(joint 1\): expected a number"):
        ExpressionTorque([True])
    with pytest.raises(InputError, match="torque: must have at least one entry"):
        ExpressionTorque([])
    with pytest.raises(InputError, match="pd.kd: must be >= 0"):
        PDController([0.0], kp=1.0, kd=-1.0)
    with pytest.raises(InputError, match="pd.feedforward: expected 1 entries"):
        PDController([0.0], kp=1.0, kd=1.0, feedforward=[1, 2])
