"""What ``identify`` writes: the identified arm file, ``report.md`` and the figures.

- ``simulator_identified.yaml``: a params file (``/**/simulator: ros__parameters:``) with
  every value of the arm, each line commented with what it is (identified, set from an
  identified combination, kept). It loads with
  :func:`aitsm_control.plant.load_simulator_params`, so ``simulator --params-file``,
  ``trial --sim-params`` and ``tune --sim-params`` take it as it is.
- ``report.md``: the prediction on the validation data, the identified combinations with
  their standard errors, the physical values next to the starting ones, the fit's
  residuals and every warning.
- ``validation_torque.png``, ``validation_position.png``: measured against predicted
  torque and position over the validation data.

This module never imports rclpy; matplotlib is used through its Agg canvas only.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import yaml

from aitsm_control.plant import ArmParams

from .fit import FITTABLE, FITTABLE_SCALARS, UNITS, VS
from .model import BASE_NAMES, BASE_TEXT, BASE_UNITS

__all__ = ['IDENTIFIED_FILE', 'REPORT_FILE', 'write_outputs', 'params_file_text']

IDENTIFIED_FILE = 'simulator_identified.yaml'
REPORT_FILE = 'report.md'
TORQUE_FIGURE = 'validation_torque.png'
POSITION_FIGURE = 'validation_position.png'


def _yaml_value(value):
    return yaml.safe_dump(value, default_flow_style=True, width=1000).strip().removesuffix(
        '\n...').strip()


def params_file_text(params: ArmParams, status, header_lines=()):
    """The params-file text of an arm, one commented line per value.

    Parameters
    ----------
    params : ArmParams
    status : dict of str to str
        Per 'field[i]': what the value is.
    header_lines : sequence of str
        Comment lines at the top.

    Returns
    -------
    str
    """
    lines = [f'# {line}' if line else '#' for line in header_lines]
    lines += ['/**/simulator:', '  ros__parameters:']
    mapping = params.to_mapping()
    for f in dataclasses.fields(ArmParams):
        value = mapping[f.name]
        if f.name in FITTABLE:
            notes = [status.get(f'{f.name}[{j}]', '') for j in (0, 1)]
            note = notes[0] if notes[0] == notes[1] else '; '.join(
                f'[{j}] {n}' for j, n in enumerate(notes))
            comment = f'{note} [{UNITS[f.name]}]'
        elif f.name in FITTABLE_SCALARS:
            comment = f'{status.get(f.name, "")} [{UNITS[f.name]}]'
        else:
            comment = 'kept from the starting file'
        lines.append(f'    # {comment}')
        lines.append(f'    {f.name}: {_yaml_value(value)}')
    return '\n'.join(lines) + '\n'


def _fmt(value, digits=4):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return '-'
    return f'{value:.{digits}g}'


def _pct(value, digits=1):
    if value is None or not math.isfinite(value):
        return '-'
    return f'{100.0 * value:.{digits}f} %'


def _table(header, rows):
    out = ['| ' + ' | '.join(header) + ' |', '| ' + ' | '.join('---' for _ in header) + ' |']
    out += ['| ' + ' | '.join(str(c) for c in row) + ' |' for row in rows]
    return out


def _physical_errors(result):
    """Standard errors of the physical values that are identified on their own."""
    base, out = result.base, {}
    for scalar, name in (('motor_inertia[1]', 'IM2'), ('coulomb_friction[0]', 'FC1'),
                         ('coulomb_friction[1]', 'FC2')):
        i = BASE_NAMES.index(name)
        if result.status.get(scalar) == 'identified' and math.isfinite(base.se[i]):
            out[scalar] = float(base.se[i])
    el = result.elastic
    if el is not None:
        for i, scalar in enumerate(el.names):
            if el.status[i] == 'identified':
                out[scalar] = float(el.rel_se[i] * el.final[i])
    vs = result.velocity_scale
    if vs is not None and result.status.get(VS, '').startswith('identified') \
            and math.isfinite(vs.se_log):
        out[VS] = float(vs.se_log * vs.written)
    return out


def _scale_section(result):
    """The lines of the velocity scale's section."""
    vs, names = result.velocity_scale, result.init.joint_names
    lines = ['## Velocity scale of the Coulomb friction (output error on the reversals)', '']
    if vs is None:
        lines += [f'Not searched: `{VS}` is {result.status.get(VS, "kept")} '
                  f'({result.params.friction_velocity_scale:.4g} rad/s; the warnings say '
                  'why).', '']
        return lines
    lo, hi = vs.interval
    rows = [['starting value', f'{vs.start:.4g} rad/s'],
            ['estimate (the minimum of the profile)', f'{vs.estimate:.4g} rad/s'],
            ['standard error of ln v_s', _fmt(vs.se_log, 3)
             + (f' ({vs.se_log * vs.estimate:.2g} rad/s)' if math.isfinite(vs.se_log) else '')],
            ['95 % interval', (f'at most {hi:.3g} rad/s (reaches the lower end of the search)'
                               if vs.one_sided else f'{lo:.3g}-{hi:.3g} rad/s')],
            ['range searched', f'{vs.bounds[0]:.3g}-{vs.bounds[1]:.3g} rad/s (the lower end: '
                               'the smallest value the plant integrates stably)'],
            ['written', f'{vs.written:.4g} rad/s ({vs.status})']]
    for j, n in enumerate(names):
        if vs.windows[j]:
            est, jlo, jhi = vs.per_joint.get(j, (math.nan, math.nan, math.nan))
            rows.append([f'{n}: {vs.windows[j]} reversals alone',
                         f'{est:.3g} rad/s, 95 % {jlo:.3g}-{jhi:.3g}'])
            rows.append([f'{n}: position residual RMS, starting value -> estimate',
                         f'{_fmt(math.degrees(vs.residual_rms_start[j]), 3)} -> '
                         f'{_fmt(math.degrees(vs.residual_rms_final[j]), 3)} deg'])
    lines += _table(['', ''], rows)
    lines += ['', f'{sum(vs.windows)} windows of {result.options.reversal_window_s:g} s centred '
              'on the reversals, each joint compared where it reverses; no trend removed. '
              f'Uncertainty: a bootstrap over the windows ({result.options.bootstrap} '
              f'resamples); {vs.evaluations} evaluations.', '']
    lines += ['| v_s [rad/s] | ' + ' | '.join(f'{v:.3g}' for v in vs.grid) + ' |',
              '| --- | ' + ' | '.join('---' for _ in vs.grid) + ' |',
              '| residual RMS [deg] | ' + ' | '.join(
                  _fmt(math.degrees(math.sqrt(p / vs.samples)), 3) if math.isfinite(p) else '-'
                  for p in vs.profile) + ' |', '']
    return lines


def render_report(result, sources, predictions, command=None, figures=()):
    """The text of ``report.md``.

    Parameters
    ----------
    result : IdentificationResult
    sources : dict
        ``fit`` (list of str), ``validation`` (str), ``data`` notes and counts.
    predictions : dict of str to Prediction or None
        ``'start'`` and ``'identified'``.
    command : str, optional
    figures : sequence of str
    """
    init, params, base = result.init, result.params, result.base
    names = init.joint_names
    lines = ['# Identification of the simulated arm', '']
    if command:
        lines += [f'`{command}`', '']
    lines += ['## Data', '']
    for text in sources['fit']:
        lines.append(f'- fit: {text}')
    lines.append(f'- validation: {sources["validation"]}')
    for note in sources.get('notes', []):
        lines.append(f'- {note}')
    lines.append(f'- starting file: {sources["init"]}')
    if result.fixed:
        lines.append(f'- kept with --fix: {", ".join(sorted(result.fixed))}')
    lines.append('')

    lines += ['## Prediction of the validation data', '']
    start, ident = predictions.get('start'), predictions.get('identified')
    if start is None or ident is None:
        lines += ['No validation data.', '']
    else:
        rows = []
        for j, joint in enumerate(names):
            rows.append([
                f'torque RMS error, {joint} [N m]', _fmt(start.torque_rms_error[j]),
                _fmt(ident.torque_rms_error[j]),
                f'{_pct(start.torque_rel_error[j])} / {_pct(ident.torque_rel_error[j])}'])
        for j, joint in enumerate(names):
            rows.append([
                f'position RMS error over {ident.horizon_s:g} s windows, {joint} [deg]',
                _fmt(math.degrees(start.position_rms_error[j])),
                _fmt(math.degrees(ident.position_rms_error[j])), ''])
        lines += _table(['prediction', 'starting file', 'identified',
                         'relative to the torque RMS (start / identified)'], rows)
        lines += ['', f'Torque: the rigid-arm torque of each file for the recorded motion, '
                  f'both filtered at {result.options.fit_cutoff_hz:g} Hz. Position: the '
                  'flexible-joint model simulated from the measured state over consecutive '
                  f'{ident.horizon_s:g} s windows, driven by the measured torque (open loop, '
                  'so it drifts with any torque error).', '']

    lines += ['## Identified combinations (base parameters, least squares)', '']
    rows = []
    for i, name in enumerate(BASE_NAMES):
        est, se = base.estimate[i], base.se[i]
        rel = se / abs(est) if math.isfinite(se) and est else float('nan')
        rows.append([f'`{name}`', BASE_TEXT[name], BASE_UNITS[name], _fmt(base.start[i]),
                     _fmt(est) if base.status[i] == 'identified' else '-',
                     _fmt(se, 2) if math.isfinite(se) else '-', _pct(rel, 2),
                     base.status[i]])
    lines += _table(['name', 'combination', 'unit', 'start', 'fitted', 'standard error',
                     'relative', 'status'], rows)
    lines += ['', f'Standard errors: moving-block bootstrap ({result.options.bootstrap} '
              f'resamples of {result.options.block_s:g} s blocks). Residual RMS: '
              + ', '.join(f'{n} {_fmt(r, 3)} N m (R² {base.r2[j]:.5f})'
                          for j, (n, r) in enumerate(zip(names, base.residual_rms,
                                                         strict=True)))
              + f'; {base.samples} samples; condition number of the scaled regressor '
              f'{base.condition:.3g}.', '']

    lines += _scale_section(result)

    el = result.elastic
    lines += ['## Elastic terms (output error)', '']
    if el is None:
        lines += ['Not run (`--no-elastic`, every elastic value kept, or too little data).',
                  '']
    else:
        rows = []
        for i, name in enumerate(el.names):
            rows.append([f'`{name}`', _fmt(el.start[i]), _fmt(el.estimate[i]),
                         _pct(el.rel_se[i]), _fmt(el.final[i]), el.status[i]])
        lines += _table(['value', 'after step 3', 'free fit', 'relative standard error', 'written',
                         'status'], rows)
        lines += ['', "Combinations the data determines (eigenvectors of the fit's covariance "
                  f'with a relative standard error up to {_pct(result.options.max_rel_se, 0)}'
                  '; the values they do not involve stay where they started):', '']
        if el.directions:
            for d in el.directions:
                lines.append(f'- `{d["combination"]}`: {d["ratio_to_start"]:.4g} x its start '
                             f'value, relative standard error {_pct(d["rel_se"])}')
        else:
            lines.append('- none')
        lines += ['', f'{el.windows} windows of {result.options.window_s:g} s; position '
                  'residual RMS (trend removed) '
                  + ', '.join(f'{n} {_fmt(math.degrees(a), 3)} -> {_fmt(math.degrees(b), 3)} '
                              'deg' for n, a, b in zip(names, el.residual_rms_start,
                                                       el.residual_rms_final, strict=True))
                  + (f'; the encoder alone accounts for {_fmt(math.degrees(el.noise_floor), 3)} '
                     'deg' if el.noise_floor else '')
                  + f'; {el.nfev} evaluations.', '']

    lines += ['## Physical values', '',
              'Only the combinations above are measured. Values marked "set from" are one '
              'consistent choice that reproduces them (the smallest relative change from the '
              'starting file), not values the data determines on their own.', '']
    rows = []
    errors = _physical_errors(result)
    for name in FITTABLE:
        for j in (0, 1):
            a, b = getattr(init, name)[j], getattr(params, name)[j]
            change = (b / a - 1.0) if a else float('nan')
            scalar = f'{name}[{j}]'
            rows.append([f'`{scalar}`', UNITS[name], _fmt(a), _fmt(b),
                         _pct(change) if a else '-',
                         _fmt(errors[scalar], 2) if scalar in errors else '-',
                         result.status[scalar]])
    for name in FITTABLE_SCALARS:
        a, b = getattr(init, name), getattr(params, name)
        rows.append([f'`{name}`', UNITS[name], _fmt(a), _fmt(b),
                     _pct(b / a - 1.0) if a else '-',
                     _fmt(errors[name], 2) if name in errors else '-', result.status[name]])
    lines += _table(['value', 'unit', 'start', 'identified', 'change', 'standard error',
                     'status'], rows)
    lines += ['', 'Kept from the starting file: every other value (link lengths, gravity, '
              'payload, encoder, limits, start pose, disturbance, rates).', '']

    lines += ['## Values clamped to their range', '',
              "Every written value lies in its range of the simulator's schema; a value the "
              'fit computed outside it (a difference such as the link viscous friction, the '
              'identified total less the motor damping) is set to the bound.', '']
    if result.clamps:
        lines += _table(['value', 'computed', 'written', 'range', 'computed from'],
                        [[f'`{c.name}`', f'{c.computed:.6g}', f'{c.written:.6g}', c.rule,
                          c.reason or '-'] for c in result.clamps])
        lines.append('')
    else:
        lines += ['None beyond round-off.', '']

    lines += ['## Warnings', '']
    lines += [f'- {w}' for w in result.warnings] or ['- none']
    lines.append('')
    if result.timing:
        lines += ['## Timing', '', ', '.join(f'{k.removesuffix("_s").replace("_", " ")} '
                                             f'{v:.1f} s' for k, v in result.timing.items()),
                  '']
    if figures:
        lines += ['## Figures', ''] + [f'![{f}]({f})' for f in figures] + ['']
    lines += ['Method and limits: `docs/identification.md`.', '']
    return '\n'.join(lines)


def _figure(n_rows, title):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 2.8 * n_rows + 0.6), layout='constrained')
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, 1, squeeze=False, sharex=True)
    fig.suptitle(title)
    return fig, axes[:, 0]


def write_figures(predictions, joint_names, out_dir):
    """Measured against predicted torque and position; returns the file names."""
    from aitsm_control.trials.report_plots import decimate_envelope

    start, ident = predictions.get('start'), predictions.get('identified')
    if start is None or ident is None:
        return []
    names = []
    fig, axes = _figure(2, 'Validation: measured and predicted torque')
    for j, ax in enumerate(axes):
        for label, values, style in (
                ('measured', ident.tau_measured[:, j], dict(color='k', linewidth=1.2)),
                ('starting file', start.tau_predicted[:, j],
                 dict(color='tab:red', linewidth=0.8, linestyle='--')),
                ('identified', ident.tau_predicted[:, j], dict(color='tab:blue',
                                                                linewidth=0.8))):
            t, y = decimate_envelope(ident.t, values)
            ax.plot(t, y, label=label, **style)
        ax.set_ylabel(f'{joint_names[j]} torque (N·m)')
        ax.legend(loc='upper right', fontsize='small')
    axes[-1].set_xlabel('time (s)')
    fig.savefig(Path(out_dir) / TORQUE_FIGURE, dpi=100)
    names.append(TORQUE_FIGURE)

    if ident.q_predicted is not None and ident.window_t.size:
        fig, axes = _figure(2, f'Validation: measured position and {ident.horizon_s:g} s '
                               'open-loop predictions from the measured state')
        t = ident.window_t
        for j, ax in enumerate(axes):
            ax.plot(t.T.ravel(), np.degrees(ident.q_measured[:, :, j].T.ravel()), color='k',
                    linewidth=1.2, label='measured')
            for label, pred, style in (('starting file', start,
                                        dict(color='tab:red', linestyle='--')),
                                       ('identified', ident, dict(color='tab:blue'))):
                if pred.q_predicted is None:
                    continue
                for w in range(t.shape[1]):
                    ax.plot(t[:, w], np.degrees(pred.q_predicted[:, w, j]), linewidth=0.8,
                            label=label if w == 0 else None, **style)
            ax.set_ylabel(f'{joint_names[j]} (deg)')
            ax.legend(loc='upper right', fontsize='small')
        axes[-1].set_xlabel('time (s)')
        fig.savefig(Path(out_dir) / POSITION_FIGURE, dpi=100)
        names.append(POSITION_FIGURE)
    return names


def write_outputs(result, out_dir, sources, predictions, command=None, plots=True):
    """Write the identified file, the report and the figures into ``out_dir``.

    Parameters
    ----------
    result : IdentificationResult
    out_dir : str or Path
        Created if missing; files of these names in it are overwritten.
    sources : dict
        See :func:`render_report`.
    predictions : dict of str to Prediction
    command : str, optional
    plots : bool

    Returns
    -------
    dict of str to Path
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    header = ['Identified by `identify` (aitsm_control) from:'] + [
        f'  {s}' for s in sources['fit']] + [
        f'starting file: {sources["init"]}',
        'Each value says what it is; report.md has the standard errors and the validation.',
        '"set from ..." values reproduce the identified combinations; the data does not',
        'determine them one by one.']
    identified = out / IDENTIFIED_FILE
    identified.write_text(params_file_text(result.params, result.status, header))
    figures = write_figures(predictions, result.init.joint_names, out) if plots else []
    report = out / REPORT_FILE
    report.write_text(render_report(result, sources, predictions, command, figures))
    return {'params': identified, 'report': report,
            'figures': [out / f for f in figures]}
