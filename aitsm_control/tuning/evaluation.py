"""Scoring one gain set over a scenario set: the two objectives of ``tune``.

For a law and a gain set, every run of the scenario set is simulated on every arm of the
arm set (the simulated arm, and with ``--robust P`` also arms with perturbed parameters)
and scored over its metric window (the last period, as the paper's tables):

- **tracking** [deg]: the mean over runs and joints of the RMSE of the measured joint angle;
  the mean MAXE is reported beside it;
- **smoothness** [N m]: the mean over runs and joints of the chattering index, the RMS of
  the tick-to-tick change of the command.

Over an arm set each objective is its worst case over the arms, so that gains are not
chosen for one model of the arm alone.

A run that diverges, stops tracking (MAXE above half the amplitude), holds the command at
the effort limit on more than :data:`SATURATION_SHARE` of its ticks, or gives a non-finite
value scores :data:`PENALTY` on both objectives, a large finite number: a study never sees
NaN, and the sampler learns to avoid the region.

This module never imports rclpy.
"""

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..trials.report import LOST_TRACKING_AMPLITUDE_SHARE, LOST_TRACKING_SATURATION_SHARE
from ..trials.scenarios import select_runs

#: Objective value of a failed run, on both objectives [deg], [N m].
PENALTY = 1000.0
#: Largest share of a run's scored ticks at the effort limit before it counts as failed.
SATURATION_SHARE = LOST_TRACKING_SATURATION_SHARE
#: Relative size and count of the nudges of :func:`nudged_spread` and
#: :func:`replica_params` (see docs/tuning.md).
NUDGE_REL = 1e-10
NUDGE_SAMPLES = 4
#: Parameters a nudge leaves alone: the structure, the safety limit and the filters.
NUDGE_HELD = ('joint_names', 'eta', 'effort_limit', 'velocity_cutoff_hz',
              'acceleration_cutoff_hz')
#: Arm parameters ``--robust`` perturbs; a link's inertia follows its mass.
ROBUST_FIELDS = ('link_masses', 'coulomb_friction', 'viscous_friction', 'cable_stiffness',
                 'motor_inertia')


def _run_metrics():
    """``run_metrics(spec, params, arm)`` by the kind of arm: the compiled closed loop for
    the paper's, the MuJoCo closed loop (or the per-tick offline run) for a model file's
    (:func:`aitsm_control.trials.sim_arm.run_metrics_for`)."""
    from ..trials.sim_arm import run_metrics_for

    def run_metrics(spec, controller_params, arm_params):
        return run_metrics_for(arm_params)(spec, controller_params, arm_params)
    return run_metrics


def offline_metrics(spec, controller_params, arm_params):
    """The metrics of ``run_metrics`` from the per-tick offline run (slower, same numbers).

    Parameters
    ----------
    spec : RunSpec
    controller_params : mapping
    arm_params : ArmParams or ModelArmParams

    Returns
    -------
    dict
        ``rmse_deg``, ``maxe_deg``, ``chattering`` [N m], ``effort_rms`` [N m],
        ``saturated_fraction``: (n,) ndarrays over the metric window; ``finite``,
        ``diverged`` (bool), ``ticks`` (int).
    """
    from ..core import trial_metrics
    from ..trials.offline import run_offline

    record = run_offline(spec, controller_params, arm_params)
    s = record.series
    start, stop = spec.window_s
    with np.errstate(invalid='ignore', over='ignore'):
        metrics = {k: np.asarray(v, dtype=float) for k, v in
                   trial_metrics(s['t'], s['q'], s['qd'], s['tau'], start, stop).items()}
        mask = (s['t'] >= start) & (s['t'] < stop)
        limit = np.asarray(record.meta['effort_limit'], dtype=float)
        metrics['saturated_fraction'] = np.mean(np.abs(s['tau'][mask]) >= limit * (1 - 1e-9),
                                                axis=0)
    finite = bool(np.all(np.isfinite(s['tau'])) and np.all(np.isfinite(s['q_true'])))
    metrics.update(finite=finite, diverged=not finite, ticks=len(s['t']))
    return metrics


def scenario_set(kind, periods=None, scenarios=None, period_scale=None, arm_params=None):
    """The runs of the paper's matrix for one law, optionally with every period scaled.

    Parameters
    ----------
    kind : {'aitsm', 'itsm'}
    periods, scenarios : iterable, optional
        Filters of :func:`~aitsm_control.trials.scenarios.select_runs` (default: all:
        T = 40, 30, 20 s with no payload and 0.5 kg at T = 40 s; any other period T > 0
        adds runs at it).
    period_scale : float, optional
        Multiply the period of every run (short runs for tests; not the paper's runs).
    arm_params : ArmParams or ModelArmParams, optional
        The arm the runs are for (:func:`aitsm_control.trials.sim_arm.runs_for_arm`): a
        model-file arm tracks about its start pose.

    Returns
    -------
    tuple of RunSpec
    """
    from ..trials.sim_arm import runs_for_arm

    specs = select_runs([kind], periods, scenarios)
    if period_scale is not None:
        specs = tuple(dataclasses.replace(s, period_s=s.period_s * float(period_scale))
                      for s in specs)
    if arm_params is not None:
        specs = runs_for_arm(specs, arm_params)
    return specs


def robust_arms(arm_params, spread, count, seed=0):
    """The arm set: the arm itself, then ``count`` arms with seeded scaled parameters.

    Parameters
    ----------
    arm_params : ArmParams
    spread : float
        P in [0, 1): each of :data:`ROBUST_FIELDS`, per joint, is multiplied by a factor
        drawn uniformly from [1 - P, 1 + P]; each link's inertia by its mass's factor.
    count : int
        Number of perturbed arms (0 with ``spread == 0``).
    seed : int
        Seed of ``numpy.random.default_rng``: the same arms on every machine and run.

    Returns
    -------
    list of (ArmParams, dict)
        Each arm with its factors ``{field: [f1, f2]}`` (empty for the arm itself).

    Raises
    ------
    ValueError
        A spread for an arm of a model file: :data:`ROBUST_FIELDS` are the paper arm's.
    """
    from ..plant import ArmParams

    arms = [(arm_params, {})]
    if spread <= 0.0 or count <= 0:
        return arms
    if not isinstance(arm_params, ArmParams):
        raise ValueError(f'--robust perturbs the paper arm ({", ".join(ROBUST_FIELDS)}); the '
                         f'arm of {arm_params.model_file} has its dynamics in the model')
    rng = np.random.default_rng(seed)
    for _ in range(count):
        factors = {name: rng.uniform(1.0 - spread, 1.0 + spread, 2).tolist()
                   for name in ROBUST_FIELDS}
        changes = {name: tuple(float(v) * f for v, f in
                               zip(getattr(arm_params, name), factors[name], strict=True))
                   for name in ROBUST_FIELDS}
        changes['link_inertias'] = tuple(
            float(v) * f for v, f in zip(arm_params.link_inertias, factors['link_masses'],
                                         strict=True))
        arms.append((arm_params.replace(**changes), factors))
    return arms


@dataclass
class Evaluation:
    """The score of one gain set.

    Attributes
    ----------
    tracking : float
        Worst case over the arms of the mean RMSE over runs and joints [deg], or
        :data:`PENALTY`.
    smoothness : float
        Worst case over the arms of the mean chattering index [N m], or :data:`PENALTY`.
    maxe : float
        Worst case over the arms of the mean MAXE [deg], or :data:`PENALTY`.
    failure : str
        Empty, or why the set was penalised (the first failed run and the rule).
    runs : list of dict
        Per run and arm: ``run``, ``arm`` (0 = the arm itself), ``rmse_deg``,
        ``maxe_deg``, ``chattering``, ``saturated_fraction`` (lists per joint).
    """

    tracking: float
    smoothness: float
    maxe: float
    failure: str = ''
    runs: list = field(default_factory=list)

    @property
    def penalized(self):
        """Whether the set failed a run (its objectives are the penalty)."""
        return bool(self.failure)

    @property
    def values(self):
        """``(tracking, smoothness)``: what the study minimises."""
        return (self.tracking, self.smoothness)


def _failure(spec, metrics):
    """Why one run counts as failed, or ''."""
    if not metrics['finite']:
        return f'{spec.name}: non-finite command or state'
    if metrics['diverged']:
        return f'{spec.name}: diverged'
    values = [metrics[k] for k in ('rmse_deg', 'maxe_deg', 'chattering', 'saturated_fraction')]
    if not all(np.all(np.isfinite(v)) for v in values):
        return f'{spec.name}: a non-finite metric'
    amplitude = np.asarray(spec.amplitude_deg, dtype=float)
    maxe = np.asarray(metrics['maxe_deg'], dtype=float)
    if np.any(maxe > LOST_TRACKING_AMPLITUDE_SHARE * amplitude):
        return (f'{spec.name}: lost tracking (MAXE {np.max(maxe):.3g} deg, more than '
                f'{LOST_TRACKING_AMPLITUDE_SHARE:g} of the amplitude)')
    sat = np.asarray(metrics['saturated_fraction'], dtype=float)
    if np.any(sat > SATURATION_SHARE):
        return (f'{spec.name}: at the effort limit on {100 * np.max(sat):.1f}% of the ticks '
                f'(more than {100 * SATURATION_SHARE:g}%)')
    return ''


def replica_params(params, kind, replica, rel=None):
    """Replica ``replica`` of a gain set: every gain times one common ``1 + e``.

    Replica 0 is ``params`` itself; replica r >= 1 multiplies every gain of the spec table
    (but the structural ones and the measurement filters) by ``1 + e``, ``e`` uniform in
    ``[-rel, rel]`` from ``numpy.random.default_rng(r)``: the same nudge for every
    candidate. One factor for all gains keeps their ratios, so every rule between them
    (mu2 > mu1, theta0 <= theta_max) still holds.
    """
    if replica == 0:
        return params
    from ..core import SPECS
    from ..core.gains import PER_JOINT, SCALAR

    rel = NUDGE_REL if rel is None else rel
    factor = 1.0 + rel * np.random.default_rng(replica).uniform(-1.0, 1.0)
    out = dict(params)
    for spec in SPECS[kind]:
        if spec.kind in (PER_JOINT, SCALAR) and spec.name not in NUDGE_HELD:
            x = np.asarray(params[spec.name], dtype=float) * factor
            out[spec.name] = x.tolist() if x.ndim else float(x)
    return out


def evaluate(params, specs, arms, run_metrics=None, replicas=1):
    """Score one full parameter mapping over a scenario set and an arm set.

    Parameters
    ----------
    params : mapping
        ``ros__parameters`` of the law (every parameter the law needs).
    specs : sequence of RunSpec
        The scenario set, all of one law.
    arms : sequence of ArmParams, or of (ArmParams, factors)
        The arm set (:func:`robust_arms`).
    run_metrics : callable, optional
        ``run_metrics(spec, params, arm) -> dict`` (default: the compiled closed loop).
    replicas : int
        Score every run on this many replicas of the gain set (:func:`replica_params`)
        and take the mean over them, per arm: a chattering index that does not hang on the
        last bits of the gains (docs/tuning.md, "How much of the chattering index is luck").

    Returns
    -------
    Evaluation
        Stops at the first failed run. A gain set the law refuses (``ValueError``) is a
        failure too, with the refusal as its reason.
    """
    run_metrics = run_metrics or _run_metrics()
    arms = [a[0] if isinstance(a, tuple) else a for a in arms]
    kind = specs[0].controller if specs else None
    runs = []
    per_arm = []
    for index, arm in enumerate(arms):
        per_replica = []
        for replica in range(replicas):
            gains = replica_params(params, kind, replica)
            rmse, maxe, chat = [], [], []
            for spec in specs:
                try:
                    metrics = run_metrics(spec, gains, arm)
                except ValueError as exc:
                    return Evaluation(PENALTY, PENALTY, PENALTY, f'refused: {exc}', runs)
                failure = _failure(spec, metrics)
                entry = {'run': spec.name, 'arm': index}
                if replicas > 1:
                    entry['replica'] = replica
                for key in ('rmse_deg', 'maxe_deg', 'chattering', 'saturated_fraction'):
                    entry[key] = [float(v) if math.isfinite(v) else None
                                  for v in np.asarray(metrics[key], dtype=float)]
                runs.append(entry)
                if failure:
                    where = ', '.join(f'{name} {value}' for name, value in
                                      (('arm', index), ('replica', replica)) if value)
                    return Evaluation(PENALTY, PENALTY, PENALTY,
                                      failure + (f' ({where})' if where else ''), runs)
                rmse.append(metrics['rmse_deg'])
                maxe.append(metrics['maxe_deg'])
                chat.append(metrics['chattering'])
            per_replica.append((np.mean(rmse), np.mean(chat), np.mean(maxe)))
        per_arm.append(np.mean(np.array(per_replica), axis=0))
    worst = np.max(np.array(per_arm), axis=0)
    return Evaluation(float(worst[0]), float(worst[1]), float(worst[2]), '', runs)




def nudged_spread(kind, params, specs, arms, rel=NUDGE_REL, samples=NUDGE_SAMPLES, seed=0,
                  run_metrics=None):
    """Both objectives with every gain nudged by a hair: how much of a score is luck.

    Each sample multiplies every gain of the spec table (but the structural ones and the
    measurement filters) by ``1 + e``, ``e`` uniform in ``[-rel, rel]`` (seeded). With the
    0.045 deg encoder, such a nudge changes which counts a run sees, and with them the
    even/odd alternation of the command that makes up much of the chattering index.

    Returns
    -------
    list of (float, float)
        ``(tracking, smoothness)`` of each sample that scored without a penalty (a nudge that
        breaks a rule, e.g. mu2 = mu1 (1 + 1 ulp), is left out).
    """
    from ..core import SPECS
    from ..core.gains import PER_JOINT, SCALAR

    names = [s.name for s in SPECS[kind] if s.kind in (PER_JOINT, SCALAR)
             and s.name not in NUDGE_HELD]
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(samples):
        moved = dict(params)
        for name in names:
            x = np.asarray(params[name], dtype=float)
            y = x * (1.0 + rng.uniform(-rel, rel, x.shape))
            moved[name] = y.tolist() if x.ndim else float(y)
        ev = evaluate(moved, specs, arms, run_metrics)
        if not ev.penalized:
            out.append(ev.values)
    return out
