"""``trial --scenario excitation``: the excitation runs and their bags (ROS-free).

The trial adds one :class:`~aitsm_control.identification.excitation.ExcitationRun` per law
to its runs and, offline, writes each run's joint_states into ``DIR/bags/<run>`` (the
simulator's conventions: :func:`~aitsm_control.identification.data.write_run_bag`), the
bag ``identify`` reads. Through the nodes it refuses: the controller node follows only its
built-in sinusoid (and a set-point on ``controller/reference``), not a multi-sine.

This module never imports rclpy.
"""

import shutil
from pathlib import Path

from .data import write_run_bag
from .excitation import excitation_runs

__all__ = ['add_excitation_runs', 'parse_band', 'write_excitation_bags']


def parse_band(text):
    """``'LOW,HIGH'`` [Hz] as a pair of floats; ValueError naming the option otherwise."""
    parts = [p.strip() for p in str(text).split(',')]
    try:
        low, high = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f'--excitation-band {text!r}: give LOW,HIGH in Hz, e.g. 0.1,2') from None
    return low, high


def add_excitation_runs(specs, args, arm_params):
    """The trial's runs with the excitation runs of ``args.excitation_kinds`` added.

    Raises
    ------
    ValueError
        A node mode (not supported yet), or a bad duration or band (the message names the
        option).
    """
    if args.mode != 'offline':
        raise ValueError(
            '--scenario excitation: only --mode offline for now; the controller node follows '
            'its built-in sinusoid, not the multi-sine (record on a real arm through a '
            'trajectory interface: docs/identification.md)')
    band = parse_band(args.excitation_band)
    try:
        runs = excitation_runs(args.excitation_kinds, arm_params, args.excitation_duration,
                               band)
    except ValueError as exc:
        raise ValueError(f'--scenario excitation: {exc}') from None
    return tuple(specs) + runs


def write_excitation_bags(records, arm_params, out_dir):
    """Write the joint_states of each excitation record into ``out_dir/bags/<name>``.

    An earlier bag of the same name is replaced, as the node modes do.

    Returns
    -------
    list of Path
    """
    written = []
    for record in records:
        if record.meta.get('scenario') != 'excitation':
            continue
        bag = Path(out_dir) / 'bags' / record.name
        if bag.exists():
            shutil.rmtree(bag)
        bag.parent.mkdir(parents=True, exist_ok=True)
        written.append(write_run_bag(record, arm_params, bag))
        print(f'wrote {bag} (joint_states of {record.name}, for identify)', flush=True)
    return written
