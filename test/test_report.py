"""The report built from synthetic run records with known errors and efforts."""

import json
import math
import re

import numpy as np
import pytest

from aitsm_control.trials.report import (
    MISSING,
    PAPER_RESULTS,
    RunRecord,
    build_results,
    decimate_envelope,
    render_markdown,
    summarize_run,
    write_report,
)

DT = 0.001


def _record(controller, scenario, period, error_deg=(1.0, 2.0), payload=0.0, effort=None,
            gains=True, amplitude=30.0, effort_limit=(40.0, 40.0)):
    """Two periods of a 30 deg sinusoid tracked with a constant error per joint [deg]."""
    t = np.arange(int(round(2 * period / DT))) * DT
    qd = np.radians(amplitude) * np.sin(2 * np.pi * t / period)[:, None] * np.ones(2)
    q = qd - np.radians(error_deg)
    tau = np.full((t.size, 2), 3.0) if effort is None else effort(t)
    series = {'t': t, 'q': q, 'qd': qd, 'tau': tau}
    if gains:
        ramp = np.linspace(0.0, 1.0, t.size)[:, None] * np.array([0.2, 0.1])
        series.update(theta=ramp, k_hat=0.2 * (1 + 5 * ramp), rho3_hat=0.5 * (1 + ramp))
    meta = {'controller': controller, 'scenario': scenario, 'period_s': period,
            'payload_kg': payload, 'window_s': [period, 2 * period],
            'amplitude_deg': [amplitude, amplitude], 'effort_limit': list(effort_limit),
            'wall_time_s': 0.25}
    return RunRecord(meta, series)


def _table_rows(text, heading):
    section = text.split(heading, 1)[1]
    rows = {}
    for line in section.splitlines():
        if line.startswith('| ---'):
            continue
        if line.startswith('|'):
            cells = [c.strip() for c in line.strip('|').split('|')]
            rows[cells[0]] = cells[1:]
        elif rows:
            break
    return rows


def _matrix(errors):
    """Records for every run of the matrix; errors maps (kind, scenario, T) to (e1, e2)."""
    return [_record(k, s, t, errors[(k, s, t)], payload=0.5 if s == 'two' else 0.0)
            for (k, s, t) in errors]


FULL = {(k, 'one', t): e for t in (40.0, 30.0, 20.0)
        for k, e in (('aitsm', (1.0, 0.5)), ('itsm', (2.0, 0.25)))}
FULL.update({('aitsm', 'two', 40.0): (1.5, 0.5), ('itsm', 'two', 40.0): (3.0, 0.25)})


# ----------------------------------------------------------------------------- metrics


def test_constant_error_gives_rmse_equal_maxe():
    summary = summarize_run(_record('aitsm', 'one', 2.0, (1.0, 2.0)))
    np.testing.assert_allclose(summary['rmse_deg'], [1.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(summary['maxe_deg'], [1.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(summary['effort_rms'], [3.0, 3.0], rtol=1e-12)
    np.testing.assert_allclose(summary['chattering'], [0.0, 0.0], atol=1e-12)
    assert summary['saturation_fraction'] == [0.0, 0.0]
    assert summary['window_s'] == [2.0, 4.0]
    assert summary['duration_s'] == pytest.approx(4.0)
    assert summary['wall_time_s'] == 0.25


def test_metrics_cover_the_second_period_only():
    record = _record('aitsm', 'one', 2.0, (0.0, 0.0))
    first_period = record.series['t'] < 2.0
    record.series['q'][first_period] += np.radians(10.0)  # a start-up transient
    summary = summarize_run(record)
    np.testing.assert_allclose(summary['maxe_deg'], [0.0, 0.0], atol=1e-12)


def test_alternating_effort_chattering_and_saturation():
    def effort(t):
        sign = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)
        return np.column_stack([2.0 * sign, np.full(t.size, 40.0)])

    summary = summarize_run(_record('itsm', 'one', 2.0, effort=effort))
    # +-2 N m flipping every tick: every difference is 4 N m.
    np.testing.assert_allclose(summary['chattering'], [4.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(summary['effort_rms'], [2.0, 40.0], rtol=1e-12)
    assert summary['saturation_fraction'] == [0.0, 1.0]


def test_gain_peaks_and_finals_over_the_whole_run():
    summary = summarize_run(_record('aitsm', 'one', 2.0))
    np.testing.assert_allclose(summary['theta_peak'], [0.2, 0.1], rtol=1e-12)
    np.testing.assert_allclose(summary['theta_final'], [0.2, 0.1], rtol=1e-12)
    np.testing.assert_allclose(summary['k_hat_peak'], [0.4, 0.3], rtol=1e-12)
    np.testing.assert_allclose(summary['rho3_hat_final'], [0.6, 0.55], rtol=1e-12)
    bare = summarize_run(_record('aitsm', 'one', 2.0, gains=False))
    assert bare['theta_peak'] is None and bare['k_hat_final'] is None


def test_true_angle_metrics_when_recorded():
    record = _record('aitsm', 'one', 2.0, (1.0, 1.0))
    record.series['q_true'] = record.series['qd'] - np.radians(0.5)
    summary = summarize_run(record)
    np.testing.assert_allclose(summary['rmse_true_deg'], [0.5, 0.5], rtol=1e-12)
    np.testing.assert_allclose(summary['rmse_deg'], [1.0, 1.0], rtol=1e-12)


def test_run_record_validates():
    good = _record('aitsm', 'one', 1.0)
    with pytest.raises(ValueError, match='meta lacks window_s'):
        RunRecord({k: v for k, v in good.meta.items() if k != 'window_s'}, good.series)
    with pytest.raises(ValueError, match='series lacks tau'):
        RunRecord(good.meta, {k: v for k, v in good.series.items() if k != 'tau'})
    with pytest.raises(ValueError, match='series qd has shape'):
        RunRecord(good.meta, dict(good.series, qd=good.series['qd'][:-1]))
    assert good.name == 'one_aitsm_T1'


# ----------------------------------------------------------------------------- tables


def test_tables_laid_out_as_the_paper_with_ratios():
    text = render_markdown(build_results(_matrix(FULL), 'offline'))
    table1 = _table_rows(text, 'Table 1.')
    assert list(table1) == ['(deg / period)', 'Proposed joint 1', 'Controller 2 joint 1',
                            'Proposed joint 2', 'Controller 2 joint 2',
                            'Proposed / Controller 2 joint 1', 'Proposed / Controller 2 joint 2']
    assert table1['(deg / period)'] == ['T = 40 s', 'T = 30 s', 'T = 20 s']
    assert table1['Proposed joint 1'] == ['1.000 (paper 0.26)', '1.000 (paper 0.36)',
                                          '1.000 (paper 0.53)']
    assert table1['Controller 2 joint 2'] == ['0.250 (paper 0.36)', '0.250 (paper 0.50)',
                                              '0.250 (paper 0.69)']
    # 1.0 / 2.0 here; 0.26 / 0.47 = 0.553 on Polaris-I.
    assert table1['Proposed / Controller 2 joint 1'][0] == '0.50 (paper 0.55)'
    assert table1['Proposed / Controller 2 joint 2'][2] == '2.00 (paper 0.67)'
    table2 = _table_rows(text, 'Table 2.')
    assert table2['Controller 2 joint 1'] == ['2.000 (paper 1.71)', '2.000 (paper 2.17)',
                                              '2.000 (paper 3.13)']
    assert table2['Proposed / Controller 2 joint 1'][1] == '0.50 (paper 0.58)'


def test_payload_table():
    text = render_markdown(build_results(_matrix(FULL), 'offline'))
    table3 = _table_rows(text, 'Table 3.')
    assert list(table3) == ['(deg)', '0.5 kg load joint 1', 'No load joint 1',
                            '0.5 kg load joint 2', 'No load joint 2',
                            '0.5 kg / no load joint 1', '0.5 kg / no load joint 2']
    assert table3['(deg)'] == ['RMSE', 'MAXE']
    assert table3['0.5 kg load joint 1'] == ['1.500 (paper 0.29)', '1.500 (paper 1.16)']
    assert table3['No load joint 2'] == ['0.500 (paper 0.22)', '0.500 (paper 0.82)']
    assert table3['0.5 kg / no load joint 1'] == ['1.50 (paper 1.12)', '1.50 (paper 1.13)']
    assert table3['0.5 kg / no load joint 2'] == ['1.00 (paper 1.09)', '1.00 (paper 1.00)']


def test_missing_runs_show_as_dash():
    records = [_record('aitsm', 'one', 40.0, (1.0, 1.0))]
    text = render_markdown(build_results(records, 'offline'))
    table1 = _table_rows(text, 'Table 1.')
    assert table1['Proposed joint 1'] == ['1.000 (paper 0.26)', f'{MISSING} (paper 0.36)',
                                          f'{MISSING} (paper 0.53)']
    assert table1['Controller 2 joint 1'][0] == f'{MISSING} (paper 0.47)'
    assert table1['Proposed / Controller 2 joint 1'][0] == f'{MISSING} (paper 0.55)'
    table3 = _table_rows(text, 'Table 3.')
    assert table3['0.5 kg load joint 1'][0] == f'{MISSING} (paper 0.29)'
    assert table3['No load joint 1'][0] == '1.000 (paper 0.26)'
    assert table3['0.5 kg / no load joint 1'][0].startswith(MISSING)


def test_extra_table_per_run():
    records = [_record('aitsm', 'one', 40.0), _record('itsm', 'one', 40.0, gains=False)]
    text = render_markdown(build_results(records, 'offline'))
    extra = _table_rows(text, 'Extra metrics per run')
    header = extra['run']
    row = dict(zip(header, extra['one_aitsm_T40'], strict=True))
    assert row['RMSE (deg)'] == '1.000 / 2.000'
    assert row['effort RMS (N·m)'] == '3.000 / 3.000'
    assert row['chattering (N·m)'] == '0.000 / 0.000'
    assert row['at limit (%)'] == '0.0 / 0.0'
    assert row['k_hat peak (1/s)'] == '0.400 / 0.300'
    assert row['wall (s)'] == '0.25'
    bare = dict(zip(header, extra['one_itsm_T40'], strict=True))
    assert bare['theta peak'] == MISSING


def test_findings_follow_the_numbers():
    # Controller 2 better on joint 2, the proposed law on joint 1, in every period.
    text = render_markdown(build_results(_matrix(FULL), 'offline'))
    findings = text.split('## Findings', 1)[1]
    assert 'the lower RMSE in 3 of 6 joint-period cells' in findings
    assert 'T = 40 s joint 1: Proposed (RMSE 1.000 vs 2.000 deg' in findings
    assert 'T = 20 s joint 2: Controller 2 (RMSE 0.500 vs 0.250 deg' in findings
    assert 'joint 1 +50.0% (paper +11.5%)' in findings
    assert 'did not track' not in findings


def test_findings_flag_a_run_that_lost_tracking():
    records = [_record('aitsm', 'one', 40.0, (20.0, 0.1)), _record('itsm', 'one', 40.0)]
    findings = render_markdown(build_results(records, 'offline')).split('## Findings', 1)[1]
    assert '**one_aitsm_T40 did not track joint 1** (MAXE 20.0 deg against a 30 deg' in findings
    assert 'joint 2**' not in findings


def test_chattering_finding_is_measured():
    def chatter(t):
        return np.where(np.arange(t.size)[:, None] % 2 == 0, 1.0, -1.0) * np.ones(2)

    records = [_record('aitsm', 'one', 40.0), _record('itsm', 'one', 40.0, effort=chatter)]
    findings = render_markdown(build_results(records, 'offline')).split('## Findings', 1)[1]
    assert 'the proposed law chattered more in 0 of 2 cells' in findings
    assert 'joint 1: Controller 2 (0.000 vs 2.000 N·m)' in findings


def test_paper_numbers_are_the_papers_tables():
    # Spot checks against Tables 1-3 of the paper.
    assert PAPER_RESULTS[('aitsm', 'one', 40.0)]['rmse_deg'] == (0.26, 0.22)
    assert PAPER_RESULTS[('itsm', 'one', 20.0)]['maxe_deg'] == (3.13, 1.94)
    assert PAPER_RESULTS[('aitsm', 'two', 40.0)] == {'rmse_deg': (0.29, 0.24),
                                                     'maxe_deg': (1.16, 0.82)}
    assert len(PAPER_RESULTS) == 7


# ----------------------------------------------------------------------------- files


def test_write_report_outputs(tmp_path):
    records = [_record('aitsm', 'one', 2.0), _record('itsm', 'one', 2.0),
               _record('aitsm', 'two', 2.0, payload=0.5)]
    config = {'aitsm': {'velocity_cutoff_hz': 0.0, 'acceleration_cutoff_hz': 0.0}}
    written = write_report(records, tmp_path / 'out', 'offline', config,
                           timing={'wall_s': 2.0, 'simulated_s': 12.0, 'x_real_time': 6.0,
                                   'jobs': 2})
    paths = written['paths']
    results = json.loads(paths['results'].read_text())
    assert results['mode'] == 'offline'
    assert results['config'] == config
    assert results['timing']['x_real_time'] == 6.0
    assert [r['name'] for r in results['runs']] == ['one_aitsm_T2', 'one_itsm_T2', 'two_aitsm_T2']
    np.testing.assert_allclose(results['runs'][0]['rmse_deg'], [1.0, 2.0], rtol=1e-12)
    names = sorted(p.name for p in paths['plots'])
    assert names == sorted(f'{s}_T2_{k}.png' for s in ('one', 'two')
                           for k in ('tracking', 'errors', 'efforts', 'gains'))
    for png in paths['plots']:
        assert png.read_bytes()[:4] == b'\x89PNG'
    report = paths['report'].read_text(encoding='utf-8')
    assert '12.0 s simulated in 2.0 s wall (6.0x real time, 2 jobs)' in report
    assert '![one_T2_errors.png](one_T2_errors.png)' in report
    # An existing directory is reused and its outputs overwritten.
    again = write_report(records[:1], tmp_path / 'out', 'offline', plots=False)
    assert len(json.loads(again['paths']['results'].read_text())['runs']) == 1


def test_non_finite_values_become_null():
    record = _record('aitsm', 'one', 1.0)
    record.series['tau'][-1, 0] = math.inf
    text = json.dumps(build_results([record], 'offline'), allow_nan=False)
    assert re.search(r'"effort_rms": \[\s*null', text)


def test_decimate_envelope_keeps_extremes():
    t = np.arange(100000) * DT
    y = np.sin(t) + np.where(np.arange(t.size) % 2 == 0, 0.1, -0.1)
    t_out, y_out = decimate_envelope(t, y, max_points=1000)
    assert t_out.size <= 1000
    assert y_out.max() == pytest.approx(y.max(), abs=1e-3)
    assert y_out.min() == pytest.approx(y.min(), abs=1e-3)
    short_t, short_y = decimate_envelope(t[:500], y[:500], max_points=1000)
    np.testing.assert_array_equal(short_y, y[:500])
