import math

import pytest

from omnilpv import ConfigError, RobotParams


def test_coefficients_match_the_independent_derivation(co):
    # values derived by hand from Table 1, with the physical back-EMF sign (docs/theory/model.md).
    assert co.A11 == pytest.approx(-3.36048, abs=1e-5)
    assert co.A22 == pytest.approx(-3.43676, abs=1e-5)
    assert co.A33 == pytest.approx(-5.73630, abs=1e-5)
    assert co.b == pytest.approx(0.394987, abs=1e-6)
    assert co.b3 == pytest.approx(3.60789, abs=1e-5)
    assert co.K11 == pytest.approx(-0.800769, abs=1e-6)
    assert co.K22 == pytest.approx(-0.948632, abs=1e-6)
    assert co.K33 == pytest.approx(-6.07456, abs=1e-5)
    assert co.omega_bar == pytest.approx(29.1310, abs=1e-4)
    assert co.B12 == co.B23 == -co.b and co.B14 == co.B21 == co.b


def test_back_emf_makes_every_diagonal_term_dissipative(co):
    assert co.A11 < 0 and co.A22 < 0 and co.A33 < 0


@pytest.mark.parametrize("field", ["Kt", "l", "r", "R", "M", "d", "J", "u_max"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_non_positive_or_non_finite_physical_parameters_are_refused(field, value):
    with pytest.raises(ConfigError, match=field):
        RobotParams.from_mapping({field: value})


@pytest.mark.parametrize("field", ["Bv", "Bvn", "Bw", "Cv", "Cvn", "Cw"])
def test_negative_friction_is_refused_and_zero_allowed(field):
    with pytest.raises(ConfigError, match=f"{field}.*>= 0"):
        RobotParams.from_mapping({field: -0.1})
    assert getattr(RobotParams.from_mapping({field: 0.0}), field) == 0.0


def test_unknown_keys_are_named(tmp_path):
    f = tmp_path / "robot.toml"
    f.write_text("[robot]\nmass = 3.0\n")
    with pytest.raises(ConfigError, match="'mass'.*allowed"):
        RobotParams.from_toml(f)


def test_toml_overrides_only_what_it_names(tmp_path):
    f = tmp_path / "robot.toml"
    f.write_text("M = 3.0\nu_max = 24\n")
    p = RobotParams.from_toml(f)
    assert p.M == 3.0 and p.u_max == 24.0 and p.J == RobotParams.paper().J


def test_bad_toml_and_missing_file(tmp_path):
    f = tmp_path / "robot.toml"
    f.write_text("M = = 3")
    with pytest.raises(ConfigError, match="not valid TOML"):
        RobotParams.from_toml(f)
    with pytest.raises(ConfigError, match="does not exist"):
        RobotParams.from_toml(tmp_path / "nope.toml")


def test_params_are_immutable():
    p = RobotParams.paper()
    with pytest.raises(AttributeError):
        p.M = 1.0  # type: ignore[misc]


def test_non_numbers_are_refused():
    with pytest.raises(ConfigError, match="'M'.*number"):
        RobotParams.from_mapping({"M": "heavy"})
