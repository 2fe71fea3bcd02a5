"""The law registry: ``controller_type`` to :class:`~aitsm_control.core.law_interface.Law`.

Every part of the package that needs a law (the controller node, the control loop, the
fused closed loop, ``trial``, ``report``, ``tune``) looks it up here. A new law is one
module with its spec table and its :class:`Law`, and one entry below (``docs/law.md``,
"Adding a law").

This module never imports rclpy.
"""

from . import law_pid, law_tdc
from .gains import AITSM_SPECS, ITSM_SPECS
from .law_interface import Law
from .laws import AITSM_DIAGNOSTICS, ITSM_DIAGNOSTICS, AitsmController, ItsmController

__all__ = ['LAWS', 'LAW_KINDS', 'get_law']

_AITSM = Law(
    kind='aitsm', label='Proposed',
    summary='aitsm = the proposed TDE-AITSM law', specs=tuple(AITSM_SPECS),
    gains_class=AitsmController.gains_class, controller_class=AitsmController,
    diagnostics=AITSM_DIAGNOSTICS, config_file='aitsm.yaml',
    tuned_config_file='aitsm_tuned.yaml', color='tab:blue')
_ITSM = Law(
    kind='itsm', label='Controller 2',
    summary="itsm = the paper's Controller 2 (ITSM of [52] with TDE)", specs=tuple(ITSM_SPECS),
    gains_class=ItsmController.gains_class, controller_class=ItsmController,
    diagnostics=ITSM_DIAGNOSTICS, config_file='itsm.yaml',
    tuned_config_file='itsm_tuned.yaml', color='tab:red')

#: Every law, by ``controller_type``, in the order of the docs and the reports.
LAWS = {law.kind: law for law in (_AITSM, _ITSM, law_pid.LAW, law_tdc.LAW)}
LAW_KINDS = tuple(LAWS)


def get_law(kind):
    """The :class:`Law` of ``controller_type`` ``kind``.

    Raises
    ------
    ValueError
        An unknown kind, naming the known ones.
    """
    try:
        return LAWS[kind]
    except (KeyError, TypeError):
        raise ValueError(f'unknown controller kind {kind!r}: expected one of '
                         f'{", ".join(LAW_KINDS)}') from None
