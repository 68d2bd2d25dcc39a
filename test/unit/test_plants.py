from mas_sync_ros.core.errors import ScenarioError
from mas_sync_ros.core.plants import manipulator, motor
from mas_sync_ros.core.userplants import plant_from_spec
import numpy as np
import pytest


pytestmark = pytest.mark.unit


@pytest.mark.parametrize('plant', [manipulator(), motor('equation'), motor('printed')])
def test_f_diff_equals_plain_difference_at_moderate_states(plant):
    rng = np.random.default_rng(0)
    x0 = rng.normal(size=plant.n) * 3
    e = rng.normal(size=(20, plant.n))
    plain = plant.nonlinearity(x0 + e) - plant.nonlinearity(x0)
    np.testing.assert_allclose(plant.nonlinearity_diff(x0, e), plain, atol=1e-12)


def test_f_diff_is_accurate_where_plain_difference_cancels():
    # Huge leader states, tiny errors: compare with the analytic first-order difference
    # J_f(x0) e (second-order terms are ~1e-18 here).
    x0 = np.array([0.0, 1e6, 0.0, 0.0])
    e = np.array([[0.0, 1e-9, 0.0, 0.0]])
    d = manipulator().nonlinearity_diff(x0, e)[0]
    expected = -0.25 * np.sin(0.5 * x0[1]) * 1e-9
    assert d[3] == pytest.approx(expected, rel=1e-6)
    assert np.all(d[:3] == 0)

    mot = motor()
    p = mot.params
    x0 = np.array([1e6, 3.0, 1e3])
    e = np.array([[1e-9, 0.0, 1e-9]])
    d = mot.nonlinearity_diff(x0, e)[0]
    k1, k3 = p['eta1'] / p['M'], p['eta3'] / p['varrho']
    row2 = -k1 * 1e-9 - k1 * (1e-9 * np.sin(x0[0]) + x0[2] * np.cos(x0[0]) * 1e-9)
    assert d[1] == pytest.approx(row2, rel=1e-6)
    assert d[2] == pytest.approx(-k3 * np.sin(x0[0]) * 1e-9, rel=1e-6)


def test_manipulator_matches_paper_and_is_unbounded():
    p = manipulator()
    assert p.A.shape == (4, 4) and p.B.shape == (4, 2)
    assert np.max(np.linalg.eigvals(p.A).real) > 0  # open-loop unstable
    np.testing.assert_allclose(p.nonlinearity(np.zeros(4)), [0, 0, 0.2, 0.5])
    assert p.lipschitz == pytest.approx(0.25)


def test_motor_damping_conventions():
    eq, pr = motor('equation'), motor('printed')
    assert eq.A[1, 1] == pytest.approx(-4.0)
    assert pr.A[1, 1] == pytest.approx(4.0)
    # The full motor right-hand side is the model's equation M d2delta = P - D d delta - ...
    x = np.array([[0.3, 1.2, 0.9]])
    p = eq.params
    dd = (p['P_W'] - p['D'] * 1.2 - p['eta1'] * 0.9 * np.sin(0.3)) / p['M']
    assert eq.rhs(x)[0, 1] == pytest.approx(dd)
    with pytest.raises(ScenarioError, match='damping'):
        motor('sideways')


def test_user_plant_from_expressions():
    p = plant_from_spec({'name': 'pend', 'A': [[0, 1], [0, 0]], 'B': [[0], [1]],
                         'f': ['0', '-sin(x[0])'], 'lipschitz': 1.0})
    x = np.array([[0.5, 0.0], [1.0, 2.0]])
    np.testing.assert_allclose(p.rhs(x)[:, 1], -np.sin(x[:, 0]))
    np.testing.assert_allclose(p.rhs(x)[:, 0], x[:, 1])


def test_user_plant_from_module_reference():
    p = plant_from_spec({'name': 'ref', 'A': [[0.1]], 'B': [[1.0]], 'f': 'numpy:zeros_like'})
    assert p.rhs(np.array([[2.0]]))[0, 0] == pytest.approx(0.2)


@pytest.mark.parametrize('spec, match', [
    ('rocket', 'plant.name: must be one of manipulator, motor'),
    ({'A': [[0, 1], [0, 0]], 'B': [[1]], 'f': ['0', '0']}, 'plant.B'),
    ({'A': [[0, 1]], 'B': [[1]], 'f': ['0']}, 'plant.A'),
    ({'A': [[0]], 'B': [[1]], 'f': ['__import__("os")']}, 'plant.f'),
    ({'A': [[0]], 'B': [[1]], 'f': ['x[3]']}, 'beyond'),
    ({'A': [[0]], 'B': [[1]], 'f': ['foo(x[0])']}, 'unknown name'),
    ({'A': [[0]], 'B': [[1]], 'f': 'nosuchmodule:f'}, 'cannot import'),
])
def test_bad_plants_are_rejected_with_the_key(spec, match):
    with pytest.raises(ScenarioError, match=match):
        plant_from_spec(spec)


@pytest.mark.parametrize('plant', [manipulator(), motor()])
def test_builtin_state_labels_are_single_names_with_units(plant):
    # A '/' splits PlotJuggler's tree of a JointState's names; the unit follows an underscore.
    assert all('/' not in label and ' ' not in label for label in plant.state_labels)
    assert len(set(plant.state_labels)) == plant.n
    assert manipulator().state_labels == ('q1_rad', 'q2_rad', 'dq1_rad_s', 'dq2_rad_s')


@pytest.mark.parametrize('labels, match', [
    (['theta_rad', 'omega [rad/s]'], r"state_labels\[1\]: 'omega \[rad/s\]' contains '/'"),
    (['theta_rad', 'theta_rad'], r"state_labels\[1\]: 'theta_rad' is given twice"),
    (['theta_rad', ''], r'state_labels\[1\]: must be a non-empty string'),
    (['theta_rad', 3], r'plant.state_labels: must be a list of strings'),
])
def test_bad_state_labels_are_rejected_with_the_label(labels, match):
    spec = {'A': [[0, 1], [0, 0]], 'B': [[0], [1]], 'f': ['0', '0'], 'state_labels': labels}
    with pytest.raises(ScenarioError, match=match):
        plant_from_spec(spec)


def test_user_state_labels_with_spaces_are_kept():
    spec = {'A': [[0, 1], [0, 0]], 'B': [[0], [1]], 'f': ['0', '0'],
            'state_labels': ['theta [rad]', 'omega [rad per s]']}
    assert plant_from_spec(spec).state_labels == ('theta [rad]', 'omega [rad per s]')
