"""Launch files: they compile, and what they start exists.

``launch`` / ``launch_ros`` are not installable here, so each file is (1) compiled and read
with ``ast``, and (2) executed against small stand-ins of the launch API that record the
actions, so that ``generate_launch_description()`` really runs and its ``Node`` s can be
checked against setup.py's console scripts and the files in config/.
"""

import ast
import os
import sys
import types
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((REPO / 'launch').glob('*.launch.py'))
CONFIGS = {p.name for p in (REPO / 'config').glob('*.yaml')}


def console_scripts():
    """{name: 'module:function'} from setup.py's entry_points, read with ast."""
    tree = ast.parse((REPO / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values, strict=True):
                if isinstance(k, ast.Constant) and k.value == 'console_scripts':
                    items = ast.literal_eval(v)
                    return dict(s.replace(' ', '').split('=', 1) for s in items)
    raise AssertionError('setup.py has no console_scripts')


# ---------------------------------------------------------------------- launch stand-ins
class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class LaunchDescription(_Recorded):
    pass


class DeclareLaunchArgument(_Recorded):
    pass


class Node(_Recorded):
    pass


class LaunchConfiguration(_Recorded):
    pass


class PathJoinSubstitution(_Recorded):
    pass


class FindPackageShare(_Recorded):
    pass


def _stub_modules():
    mods = {
        'launch': {'LaunchDescription': LaunchDescription},
        'launch.actions': {'DeclareLaunchArgument': DeclareLaunchArgument},
        'launch.substitutions': {'LaunchConfiguration': LaunchConfiguration,
                                 'PathJoinSubstitution': PathJoinSubstitution},
        'launch_ros': {},
        'launch_ros.actions': {'Node': Node},
        'launch_ros.substitutions': {'FindPackageShare': FindPackageShare},
    }
    out = {}
    for name, attrs in mods.items():
        m = types.ModuleType(name)
        m.__dict__.update(attrs)
        out[name] = m
    return out


def _resolve(sub, args):
    """Evaluate a recorded substitution with launch arguments `args` (strings)."""
    if isinstance(sub, str):
        return sub
    if isinstance(sub, FindPackageShare):
        return f'<share:{sub.args[0]}>'
    if isinstance(sub, LaunchConfiguration):
        return args[sub.args[0]]
    if isinstance(sub, PathJoinSubstitution):
        parts = [_resolve(p, args) for p in sub.args[0]]
        flat = []
        for p in parts:
            flat.extend(p if isinstance(p, list) else [p])
        return os.path.join(*flat)
    if isinstance(sub, list):
        return [_resolve(p, args) for p in sub]
    raise AssertionError(f'unexpected substitution {sub!r}')


def run_launch_file(path, monkeypatch):
    for name, mod in _stub_modules().items():
        monkeypatch.setitem(sys.modules, name, mod)
    code = compile(path.read_text(), str(path), 'exec')
    scope = {'__file__': str(path), '__name__': 'launch_file'}
    exec(code, scope)  # our own launch file, run against the stand-ins
    ld = scope['generate_launch_description']()
    assert isinstance(ld, LaunchDescription)
    actions = ld.args[0]
    declared = {a.args[0]: a.kwargs['default_value'] for a in actions
                if isinstance(a, DeclareLaunchArgument)}
    nodes = [a for a in actions if isinstance(a, Node)]
    return declared, nodes


# ---------------------------------------------------------------------- tests
def test_the_launch_files_exist():
    assert {p.name for p in LAUNCH_FILES} == {
        'sim_and_controller.launch.py', 'controller.launch.py'}


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_compiles_and_defines_generate_launch_description(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    compile(tree, str(path), 'exec')
    names = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert 'generate_launch_description' in names
    assert ast.get_docstring(tree), 'a docstring with the usage'


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_launched_nodes_exist(path, monkeypatch):
    scripts = console_scripts()
    declared, nodes = run_launch_file(path, monkeypatch)
    assert nodes
    for node in nodes:
        kw = node.kwargs
        assert kw['package'] == 'aitsm_control'
        assert kw['executable'] in scripts, kw['executable']
        module = scripts[kw['executable']].split(':')[0]
        assert (REPO / (module.replace('.', '/') + '.py')).is_file(), module
        assert kw['name'] == kw['executable']  # node name = the params files' top key
        for params in kw['parameters']:
            file = _resolve(params, declared)
            assert file.startswith('<share:aitsm_control>/config/'), file
            assert os.path.basename(file) in CONFIGS, file


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_controller_config_argument_picks_a_config(path, monkeypatch):
    declared, nodes = run_launch_file(path, monkeypatch)
    assert declared['controller_config'] == 'aitsm.yaml'
    assert declared['namespace'] == ''
    (ctrl,) = [n for n in nodes if n.kwargs['executable'] == 'controller']
    for choice in ('aitsm.yaml', 'itsm.yaml'):
        args = dict(declared, controller_config=choice)
        assert _resolve(ctrl.kwargs['parameters'][0], args) == \
            f'<share:aitsm_control>/config/{choice}'
    args = dict(declared, controller_config='/robot/tuned.yaml')  # an absolute path wins
    assert _resolve(ctrl.kwargs['parameters'][0], args) == '/robot/tuned.yaml'


def test_sim_and_controller_starts_both_with_their_configs(monkeypatch):
    declared, nodes = run_launch_file(REPO / 'launch' / 'sim_and_controller.launch.py',
                                      monkeypatch)
    got = {n.kwargs['name']: os.path.basename(_resolve(n.kwargs['parameters'][0], declared))
           for n in nodes}
    assert got == {'simulator': 'simulator.yaml', 'controller': 'aitsm.yaml'}
    for n in nodes:  # one namespace for both, so that their relative topics meet
        assert isinstance(n.kwargs['namespace'], LaunchConfiguration)
        assert n.kwargs['namespace'].args[0] == 'namespace'


def test_config_files_name_the_nodes_the_launch_files_start():
    import yaml

    def node_names(name):
        # 'controller', '/controller' or '/**/controller' (any namespace)
        return {k.rsplit('/', 1)[-1] for k in yaml.safe_load(
            (REPO / 'config' / name).read_text())}

    assert node_names('simulator.yaml') == {'simulator'}
    for name in ('aitsm.yaml', 'itsm.yaml'):
        assert node_names(name) == {'controller'}


def test_setup_py_installs_the_launch_files():
    text = (REPO / 'setup.py').read_text()
    assert "glob('launch/*.launch.py')" in text
