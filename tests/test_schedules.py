import pytest

from sb3_gasil.adversarial.schedules import ProgressiveSchedule


def test_public_code_defaults_at_phase_boundaries():
    s = ProgressiveSchedule()
    assert s.unit == "disc_updates"
    assert s.alpha(0) == 0.0
    assert s.alpha(2000) == 0.0
    assert s.alpha(2001) == pytest.approx(1 / 3000)
    assert s.alpha(3500) == pytest.approx(0.5)
    assert s.alpha(5000) == 1.0
    assert s.alpha(10**9) == 1.0
    assert s.full_at == 5000


def test_no_growth_phase_jumps():
    s = ProgressiveSchedule(stable_steps=10, growth_steps=0, unit="env_steps")
    assert s.alpha(10) == 0.0 and s.alpha(11) == 1.0


def test_bad_arguments():
    with pytest.raises(ValueError, match="unit"):
        ProgressiveSchedule(unit="epochs")
    with pytest.raises(ValueError, match="growth_steps"):
        ProgressiveSchedule(growth_steps=-1)
