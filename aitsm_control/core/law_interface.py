"""What a control law is to the rest of the package: one :class:`Law` per ``controller_type``.

A law is a module that defines

- its **spec table**: a list of :class:`~aitsm_control.core.schema.ParamSpec`, ``joint_names``
  first (the node's parameters, their descriptors, the docs tables, the checks of ``tune``);
- its **gain class**: ``from_mapping(params, dt)`` builds validated, immutable gains from a
  ``ros__parameters`` mapping, ``check()`` holds the rules between parameters,
  ``replace(**changes)`` and ``to_mapping()``; :class:`~aitsm_control.core.gains.SpecGains`
  is one whose fields are the spec table;
- its **law object**, a :class:`~aitsm_control.core.laws._TdeLaw` subclass: the ROS-free
  ``reset(q0, tau0)``, ``step(q, qd, dqd, ddqd) -> tau``, ``set_gains(gains)`` (gains swapped
  whole between ticks), ``record_applied``, ``status`` / ``status_text()``,
  ``diagnostic_array()`` / ``diagnostics()``;
- its **compiled tick** (``law_object.kernel``), one numba function with the signature of
  :func:`~aitsm_control.core.laws._aitsm_tick` on the law object's packed arrays
  (``law_object.kernel_arguments()``), which the fused closed loop of ``tune`` and
  ``trial --mode offline`` calls (:mod:`aitsm_control.simulation.closed_loop`);
- the **diagnostics** it writes: which rows of the shared vocabulary
  :data:`~aitsm_control.core.laws.DIAGNOSTIC_NAMES` it fills, and what each means for it
  (the others stay 0); the controller's ``controller/state`` rows and the trial records
  carry them;
- what ``tune`` needs beyond the spec table: the gains it holds by default
  (``tune_held``), default search ranges where ``[p/10, 10 p]`` around the base value does
  not apply (``tune_ranges``), and the rules its parametrisation keeps built in (the
  names the space knows: ``mu2 > mu1``, ``theta0 <= theta_max``, the switching term).

and one :class:`Law` entry in :data:`aitsm_control.core.registry.LAWS`. Nothing else names a
law: the node, the loop, the state layout, the fused loop, ``trial``, ``report`` and ``tune``
take what they need from the registry. ``docs/law.md``, "Adding a law", has the steps.

This module never imports rclpy.
"""

from dataclasses import dataclass, field

__all__ = ['Law']


@dataclass(frozen=True)
class Law:
    """One control law, as the package knows it.

    Parameters
    ----------
    kind : str
        Its ``controller_type``.
    label : str
        Its name in tables and figures (``'Proposed'``, ``'JTC PID'``).
    summary : str
        One sentence for the ``controller_type`` parameter's description.
    specs : tuple of ParamSpec
        Its spec table, ``joint_names`` first.
    gains_class : type
        Built with ``gains_class.from_mapping(params, dt)``.
    controller_class : type
        The law object, built with ``controller_class(gains)``.
    diagnostics : mapping of str to str
        The rows of :data:`~aitsm_control.core.laws.DIAGNOSTIC_NAMES` it writes, with their
        meaning and unit for this law.
    tune_held : tuple of str
        Gains ``tune`` holds at the base file's value unless ``--space`` opens them (besides
        the structural ones, the effort limit and the filters every law holds).
    tune_ranges : mapping of str to (float, float, bool)
        Default search range ``(lo, hi, log)`` of a gain, in place of ``[p/10, 10 p]``.
    config_file : str
        Its params file in ``config/`` (the gains ``trial`` runs and ``tune`` starts from).
    tuned_config_file : str
        Its params file in ``config/`` with gains from ``tune`` (the comparison of the laws
        tuned with the same budget).
    color : str
        Its matplotlib colour in the figures of ``trial`` and ``tune``.
    """

    kind: str
    label: str
    summary: str
    specs: tuple
    gains_class: type
    controller_class: type
    diagnostics: dict
    tune_held: tuple = ()
    tune_ranges: dict = field(default_factory=dict)
    config_file: str = ''
    tuned_config_file: str = ''
    color: str = ''

    @property
    def kernel(self):
        """The compiled tick (a numba dispatcher) of the law object."""
        return self.controller_class._tick

    def defaults(self, joint_names):
        """Every parameter of the spec table at its default for these joints (a mapping)."""
        n = len(joint_names)
        out = {s.name: s.default_value(n) for s in self.specs}
        out['joint_names'] = list(joint_names)
        return out

    def make_gains(self, params, dt):
        """Validated gains from a ``ros__parameters`` mapping (``ValueError`` naming the
        parameter, its value and the rule)."""
        return self.gains_class.from_mapping(params, dt)

    def make_controller(self, params, dt):
        """A reset law object from a ``ros__parameters`` mapping."""
        return self.controller_class(self.make_gains(params, dt))
