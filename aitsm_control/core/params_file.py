"""Reading ROS 2 params files (``<node>: ros__parameters: ...``) without ROS.

The core, the plant and the trial tools read the same files the nodes are started with,
with the same node-name matching as ROS, so that a file means one thing everywhere.
"""

from pathlib import Path

import yaml


def load_params_file(path, node_name=None):
    """Read the ``ros__parameters`` of one node from a ROS 2 params file.

    Parameters
    ----------
    path : str or Path
    node_name : str, optional
        Node whose parameters to read; entries for ``name``, ``/name``, ``/**/name`` and
        ``/**`` all apply, as in ROS. Default: the file's only top-level entry.

    Returns
    -------
    dict

    Raises
    ------
    FileNotFoundError
        Naming the path.
    ValueError
        If the file is not a params file of that form (the message names the path).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'params file not found: {path}')
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f'{path}: not valid YAML: {exc}') from None
    if not isinstance(data, dict) or not data:
        raise ValueError(f'{path}: expected a mapping "<node>: ros__parameters: ..."')
    if node_name is None:
        if len(data) != 1:
            raise ValueError(f'{path}: holds nodes {sorted(data)}; name the one to read')
        node_name = next(iter(data))
        keys = [node_name]
    else:
        # ROS matches 'name', '/name', '/**/name' (any namespace) and '/**' (every node);
        # the more specific entry wins where they overlap.
        bare = node_name.rsplit('/', 1)[-1]
        order = ['/**', f'/**/{bare}', bare, f'/{bare}', node_name]
        keys = sorted((k for k in data if k in order), key=order.index)
    if not keys:
        raise ValueError(f'{path}: no entry for node {node_name!r} (has {sorted(data)})')
    params = {}
    for key in keys:
        entry = data[key]
        if not isinstance(entry, dict) or not isinstance(entry.get('ros__parameters'), dict):
            raise ValueError(f'{path}: {key!r} has no "ros__parameters" mapping')
        params.update(entry['ros__parameters'])
    return params
