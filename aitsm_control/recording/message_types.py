"""Message types of recorded topics: the Python class to subscribe with, the definition and
type hash to store in the bag (ROS-free).

A topic's type is found from its publishers; its definition text and RIHS01 hash come from the
``rosbags`` Jazzy typestore, or for a type it does not know (a robot's own messages) from the
installed ``share/<package>/msg/<Name>.msg`` files, as rosbag2 reads them.
"""

import importlib
import os
import sys
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype, TypesysError

__all__ = ['JAZZY_TYPESTORE', 'UnrecordableTopic', 'import_message_type', 'message_definition',
           'register_from_share']

#: The typestore definitions and hashes come from (one per process: registering is shared).
JAZZY_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class UnrecordableTopic(Exception):
    """A topic cannot be recorded (type not importable or definition not found)."""


def import_message_type(msgtype):
    """Import the Python class of a ROS message type.

    Parameters
    ----------
    msgtype : str
        E.g. ``sensor_msgs/msg/JointState``.

    Returns
    -------
    type

    Raises
    ------
    UnrecordableTopic
        If the type's package is not installed.
    """
    try:
        package, interface, name = msgtype.split('/')
        return getattr(importlib.import_module(f'{package}.{interface}'), name)
    except (ValueError, ImportError, AttributeError) as exc:
        raise UnrecordableTopic(f'message type {msgtype} is not importable: {exc}') from None


def _message_search_dirs():
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(prefix) / 'share' for prefix in prefixes]


def _referenced_types(node):
    """Yield the type names a rosbags field definition refers to."""
    if isinstance(node, tuple):
        if len(node) == 2 and node[0] == Nodetype.NAME and isinstance(node[1], str):
            yield node[1]
            return
        for item in node:
            yield from _referenced_types(item)
    elif isinstance(node, list):
        for item in node:
            yield from _referenced_types(item)


def register_from_share(typestore, msgtype):
    """Register a message type (and what it uses) from installed ``.msg`` files.

    For types the Jazzy typestore of ``rosbags`` does not know (a robot's own messages),
    reads ``share/<package>/msg/<Name>.msg`` under ``AMENT_PREFIX_PATH`` (and this Python
    prefix), as rosbag2 reads the installed definitions.

    Parameters
    ----------
    typestore : rosbags.typesys.store.Typestore
        Store to register into.
    msgtype : str
        E.g. ``my_robot_msgs/msg/Status``.

    Raises
    ------
    UnrecordableTopic
        If a definition file is not found.
    """
    pending = [msgtype]
    found = {}
    while pending:
        name = pending.pop()
        if name in found or name in typestore.fielddefs:
            continue
        package, interface, base = name.split('/')
        for share in _message_search_dirs():
            path = share / package / interface / f'{base}.msg'
            if path.is_file():
                found.update(get_types_from_msg(path.read_text(encoding='utf-8'), name))
                break
        else:
            raise UnrecordableTopic(
                f'no definition of {name} found (looked for {package}/{interface}/{base}.msg '
                f'under {", ".join(str(d) for d in _message_search_dirs())})'
            )
        pending.extend(_referenced_types(found[name][1]))
    typestore.register(found)


def message_definition(msgtype, typestore=JAZZY_TYPESTORE):
    """The definition text and RIHS01 type hash of ``msgtype``, as rosbag2 stores them.

    Parameters
    ----------
    msgtype : str
        E.g. ``sensor_msgs/msg/JointState``.
    typestore : rosbags.typesys.store.Typestore, optional

    Returns
    -------
    msgdef, rihs01 : str

    Raises
    ------
    UnrecordableTopic
        If the definition (or one it uses) is not found or incomplete.
    """
    if msgtype not in typestore.fielddefs:
        register_from_share(typestore, msgtype)
    try:
        msgdef, _ = typestore.generate_msgdef(msgtype, ros_version=2)
        return msgdef, typestore.hash_rihs01(msgtype)
    except TypesysError as exc:
        raise UnrecordableTopic(f'definition of {msgtype} is incomplete: {exc}') from None
