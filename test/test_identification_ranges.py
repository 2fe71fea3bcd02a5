"""Every value identify writes lies in the range of the simulator's schema (ranges.py)."""

import numpy as np
import pytest

from aitsm_control.identification.fit import _apply_elastic, _get, _log_bounds, _with
from aitsm_control.identification.ranges import ROUND_OFF, clamp, value_range
from aitsm_control.plant import ArmParams
from aitsm_control.plant.params import ARM_PARAMS

SHIPPED = ArmParams()


def test_the_ranges_are_the_schema_s():
    for spec in ARM_PARAMS:
        if spec.lower is None and spec.upper is None:
            continue
        name = f'{spec.name}[0]' if isinstance(getattr(SHIPPED, spec.name), tuple) \
            else spec.name
        lower, upper, lower_open, _, _ = value_range(name, SHIPPED)
        assert lower == (spec.lower if spec.lower is not None else -np.inf)
        assert lower_open == spec.lower_open
        if spec.name != 'link_com':
            assert upper == (spec.upper if spec.upper is not None else np.inf)
    # the rule between values: a centre of mass lies on its link
    assert value_range('link_com[1]', SHIPPED)[1] == SHIPPED.link_lengths[1]


def test_a_difference_at_its_bound_is_written_in_range_without_a_report():
    # The motor damping at the upper bound of the output error's search: the link's viscous
    # friction (the total less the motor's damping) is then 0 up to round-off, which came out
    # as -5.55e-17 and made the written file one the simulator refuses.
    names = ['motor_damping[0]', 'motor_damping[1]']
    upper = _log_bounds(SHIPPED, names)[1]
    values = np.array([_get(SHIPPED, n) for n in names]) * np.exp(upper)
    raw = [_get(SHIPPED, f'viscous_friction[{j}]') + _get(SHIPPED, n) - v
           for j, (n, v) in enumerate(zip(names, values, strict=True))]
    assert min(raw) < 0.0                   # the round-off the clamp is for
    clamps = []
    arm = _apply_elastic(SHIPPED, names, values, clamps)
    assert min(arm.viscous_friction) >= 0.0
    np.testing.assert_allclose(arm.viscous_friction, (0.0, 0.0), rtol=0, atol=1e-15)
    assert clamps == []                     # round-off is not reported
    ArmParams.from_mapping(arm.to_mapping())  # the schema takes every value


def test_a_clamp_beyond_round_off_is_recorded():
    clamps = []
    arm = _with(SHIPPED, {'viscous_friction[1]': -0.02, 'link_com[0]': 0.4,
                          'link_inertias[1]': -1e-3, 'coulomb_friction[0]': 0.25}, clamps,
                {'viscous_friction[1]': 'FV2 less the kept motor_damping[1]'})
    assert arm.viscous_friction[1] == 0.0
    assert arm.link_com[0] == SHIPPED.link_lengths[0]
    assert 0.0 < arm.link_inertias[1] < 1e-7
    assert arm.coulomb_friction[0] == 0.25              # in range: as computed
    by_name = {c.name: c for c in clamps}
    assert set(by_name) == {'viscous_friction[1]', 'link_com[0]', 'link_inertias[1]'}
    c = by_name['viscous_friction[1]']
    assert (c.computed, c.written, c.rule) == (-0.02, 0.0, '>= 0')
    assert c.text('N m s/rad') == (
        'viscous_friction[1] came out as -0.02 N m s/rad (FV2 less the kept '
        'motor_damping[1]), outside its range >= 0; written as 0 N m s/rad')
    assert by_name['link_com[0]'].rule == '[0, link_lengths[0] = 0.35]'


def test_round_off_is_relative_to_the_value_replaced():
    clamps = []
    assert clamp('viscous_friction[0]', -0.5 * ROUND_OFF * 0.1, SHIPPED, 0.1,
                 clamps=clamps) == 0.0
    assert clamps == []
    assert clamp('viscous_friction[0]', -2.0 * ROUND_OFF * 0.1, SHIPPED, 0.1,
                 clamps=clamps) == 0.0
    assert len(clamps) == 1
    with pytest.raises(ValueError, match='NaN'):
        clamp('viscous_friction[0]', float('nan'), SHIPPED)
