"""Optuna studies of ``tune``: storage, study set-up, the trial budget and the workers.

Every worker, in this process, in another process on this machine or on another machine,
does the same: load the study from the shared storage, and while the study has fewer than
``budget`` trials done or under way, ask optuna for a point, score it
(:func:`~aitsm_control.tuning.evaluation.evaluate`) and tell optuna the two objective
values. Nothing else coordinates the workers: the storage is the only shared state.

- Storage: by default a journal file in the output directory (optuna's
  ``JournalFileBackend``, safe for several processes on one machine); ``--storage URL``
  an optuna RDB storage (``sqlite:///file.db``, ``postgresql://...``), which many machines
  can share, with a heartbeat so that a trial whose machine died is failed and redone.
- Budget: ``budget`` complete trials per study. On one machine the check and the ask
  happen under a file lock, so the workers stop at exactly ``budget``; machines that share
  a database can each start a last trial at the same moment, so the study can end a
  trial or two over, and the outputs use the first ``budget`` complete trials by number.
- Interruption: a worker interrupted by SIGINT marks its trial under way as failed (it
  does not count) and stops; every complete trial stays in the storage, and the same
  command resumes the study up to its budget.

This module never imports rclpy.
"""

import contextlib
import fcntl
import os
import signal
import socket
import threading
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import optuna
from optuna.trial import TrialState

from .evaluation import PENALTY, evaluate
from .space import SearchSpace

#: Journal file of the default storage, in the output directory.
JOURNAL_NAME = 'tune.journal'
#: Lock file of the budget check, in the output directory.
LOCK_NAME = 'tune.lock'
#: Heartbeat of a trial under way in an RDB storage [s], and the grace before it is stale.
HEARTBEAT_S = 30
HEARTBEAT_GRACE_S = 120
#: Samplers ``--sampler`` offers.
SAMPLERS = ('tpe', 'nsga2', 'random')
#: Study attributes that must match for a study to be resumed.
SIGNATURE_KEYS = ('space', 'scenarios', 'arms', 'replicas')


class StudyError(ValueError):
    """A storage that cannot be opened or a study that cannot be resumed as asked."""


def open_storage(url, out_dir):
    """The optuna storage of a run.

    Parameters
    ----------
    url : str or None
        An RDB URL (``sqlite:///path.db``, ``postgresql://user@host/db``, ...), or None
        for a journal file ``out_dir/tune.journal``.
    out_dir : Path

    Raises
    ------
    StudyError
        The storage cannot be opened (the message names the URL and the reason).
    """
    if url is None:
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalFileBackend, JournalFileOpenLock

        path = Path(out_dir) / JOURNAL_NAME
        try:
            return JournalStorage(JournalFileBackend(str(path),
                                                     lock_obj=JournalFileOpenLock(str(path))))
        except OSError as exc:
            raise StudyError(f'journal file {path}: {exc}') from None
    if '://' not in url:
        raise StudyError(f'--storage {url}: not a database URL (e.g. sqlite:///study.db, '
                         'postgresql://user@host/db)')
    try:
        with warnings.catch_warnings():  # the heartbeat is marked experimental
            warnings.simplefilter('ignore', optuna.exceptions.ExperimentalWarning)
            return optuna.storages.RDBStorage(url, heartbeat_interval=HEARTBEAT_S,
                                              grace_period=HEARTBEAT_GRACE_S)
    except Exception as exc:  # sqlalchemy's errors, ImportError of a missing driver, ...
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise StudyError(f'--storage {url}: cannot be opened: {first}') from None


def make_sampler(name, seed):
    """The optuna sampler of ``--sampler`` (seeded)."""
    if name == 'tpe':
        # multivariate: the gains act together (k3 with k4, mu1 with mu2); constant_liar:
        # workers in parallel do not all sample the same region.
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True)
    if name == 'nsga2':
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=20)
    if name == 'random':
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f'unknown sampler {name!r}: choose from {", ".join(SAMPLERS)}')


@dataclass
class StudyConfig:
    """Everything a worker needs to join a study (plain, picklable data).

    ``specs`` and ``arms`` are the scenario set and the arm set; ``signature`` is stored
    with the study and must match on resume.
    """

    kind: str
    study_name: str
    storage_url: str | None
    out_dir: Path
    base: dict
    space: dict
    fix: dict
    specs: tuple
    arms: list
    signature: dict
    budget: int
    sampler: str = 'tpe'
    seed: int = 0
    attrs: dict = field(default_factory=dict)
    replicas: int = 1

    def search_space(self):
        return SearchSpace(self.kind, self.base, self.space, self.fix)


def create_or_resume(config, storage):
    """Create the study, or load it and check that it is the same search.

    The base point (the paper's gains, or the base params file's) is queued as the first
    trial of a new study: it is on the same footing as every other point, and the front
    can be compared with it.

    Raises
    ------
    StudyError
        The study exists with another search space, scenario set or arm set.
    """
    sampler = make_sampler(config.sampler, config.seed)
    try:  # loading first writes nothing to a study that is refused below
        study = optuna.load_study(study_name=config.study_name, storage=storage,
                                  sampler=sampler)
    except KeyError:
        study = optuna.create_study(storage=storage, study_name=config.study_name,
                                    directions=['minimize', 'minimize'], load_if_exists=True,
                                    sampler=sampler)
    if len(study.directions) != 2:
        raise StudyError(f'study {config.study_name!r} in this storage is not a study of '
                         'tune (it has one objective); use another --study name')
    attrs = study.user_attrs
    if 'signature' in attrs:
        old = attrs['signature']
        for key in SIGNATURE_KEYS:
            if old.get(key) != config.signature.get(key):
                what = {'space': 'search space', 'scenarios': 'scenario set',
                        'arms': 'arm set', 'replicas': 'replica count'}[key]
                raise StudyError(
                    f'study {config.study_name!r} in this storage was made with another '
                    f'{what}; use another --study name or --out directory, or the options '
                    'it was made with')
    else:
        study.set_user_attr('signature', config.signature)
        for key, value in config.attrs.items():
            study.set_user_attr(key, value)
    if not study.get_trials(deepcopy=False):
        space = config.search_space()
        try:
            study.enqueue_trial(space.encode({}), user_attrs={'base_point': True})
        except ValueError:
            pass  # the base point lies outside a narrowed --space: nothing to queue
    return study


def fail_stale_local_trials(study):
    """Mark trials left RUNNING by a killed run as failed (local storage, no other run)."""
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        study.tell(trial.number, state=TrialState.FAIL)


def counts(study):
    """``(complete, running)`` trials of a study."""
    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING))
    done = sum(t.state == TrialState.COMPLETE for t in trials)
    return done, len(trials) - done


def first_complete(study, budget):
    """The first ``budget`` complete trials by number (the study's result)."""
    trials = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)),
                    key=lambda t: t.number)
    return trials[:budget]


@contextlib.contextmanager
def _file_lock(path):
    with open(path, 'a') as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


class _Heartbeat:
    """Records a trial's heartbeat in an RDB storage while it is scored."""

    def __init__(self, storage, trial_id):
        self.storage, self.trial_id = storage, trial_id
        self.done = threading.Event()
        self.thread = None
        if getattr(storage, 'heartbeat_interval', None) is not None \
                and hasattr(storage, 'record_heartbeat'):
            storage.record_heartbeat(trial_id)
            self.thread = threading.Thread(target=self._beat, daemon=True)
            self.thread.start()

    def _beat(self):
        while not self.done.wait(HEARTBEAT_S):
            with contextlib.suppress(Exception):
                self.storage.record_heartbeat(self.trial_id)

    def stop(self):
        self.done.set()
        if self.thread is not None:
            self.thread.join()


class Interrupted(Exception):
    """Raised in a worker when SIGINT came (the trial under way is failed first)."""


class InterruptState:
    """SIGINT handling of ``tune``: the first SIGINT stops the study cleanly.

    The handler forwards the signal to the worker processes (``forward_to``), notes it
    (``seen``) and raises :class:`Interrupted` only while a trial is being scored
    (``armed``), never in the middle of a write to the storage. Later SIGINTs are only
    forwarded.
    """

    def __init__(self):
        self.seen = False
        self.armed = False
        self.forward_to = []

    def install(self):
        signal.signal(signal.SIGINT, self._handler)

    def restore(self):
        signal.signal(signal.SIGINT, signal.default_int_handler)

    def _handler(self, signum, frame):
        for pid in self.forward_to:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGINT)
        if self.seen:
            return
        self.seen = True
        if self.armed:
            self.armed = False
            raise Interrupted()


_INTERRUPT = InterruptState()


def interrupt_state():
    """The process's :class:`InterruptState`."""
    return _INTERRUPT


def run_worker(config, worker_index=0, on_trial=None, storage=None):
    """Score trials of one study until its budget is reached or SIGINT comes.

    Parameters
    ----------
    config : StudyConfig
    worker_index : int
        Offsets the sampler's seed, so that parallel workers do not draw alike.
    on_trial : callable, optional
        ``on_trial(frozen_trial)`` after each trial this worker finished.
    storage : optuna storage, optional
        Default: opened from ``config`` (a worker process opens its own).

    Returns
    -------
    int
        Trials this worker completed.

    Raises
    ------
    Interrupted
        After the trial under way was marked failed.
    """
    storage = storage or open_storage(config.storage_url, config.out_dir)
    study = optuna.load_study(study_name=config.study_name, storage=storage,
                              sampler=make_sampler(config.sampler, config.seed + worker_index))
    space = config.search_space()
    rdb = isinstance(storage, optuna.storages.RDBStorage)
    lock_path = Path(config.out_dir) / LOCK_NAME
    completed = 0
    state = interrupt_state()
    while True:
        trial = None
        heartbeat = None
        if state.seen:
            raise Interrupted()
        try:
            if rdb:
                optuna.storages.fail_stale_trials(study)
            with _file_lock(lock_path):
                done, running = counts(study)
                if done + running >= config.budget:
                    return completed
                trial = study.ask()
            heartbeat = _Heartbeat(storage, trial._trial_id)
            gains = space.suggest(trial)
            state.armed = True
            try:
                evaluation = evaluate(space.to_params(gains, check=False), config.specs,
                                      config.arms, replicas=config.replicas)
            finally:
                state.armed = False
            trial.set_user_attr('gains', gains)
            trial.set_user_attr('maxe_deg', evaluation.maxe)
            trial.set_user_attr('failure', evaluation.failure)
            trial.set_user_attr('runs', evaluation.runs)
            trial.set_user_attr('worker', f'{socket.gethostname()}:{os.getpid()}')
            heartbeat.stop()
            frozen = study.tell(trial, list(evaluation.values))
            completed += 1
            if on_trial is not None:
                on_trial(frozen)
        except (Interrupted, KeyboardInterrupt):
            if heartbeat is not None:
                heartbeat.stop()
            if trial is not None:
                with contextlib.suppress(Exception):
                    study.tell(trial, state=TrialState.FAIL)
            raise Interrupted() from None


def _worker_process(config, worker_index, status):
    """Entry of a worker process (``multiprocessing`` spawn): exit 0 done, 130 interrupted."""
    interrupt_state().install()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        run_worker(config, worker_index)
    except Interrupted:
        os._exit(130)
    except Exception as exc:  # reported by the parent, which names the worker
        status.put(f'worker {worker_index}: {type(exc).__name__}: {exc}')
        status.close()
        status.join_thread()  # the message is in the pipe before the process goes
        os._exit(1)


def best_so_far(study):
    """``(complete trials, best tracking, best smoothness)`` over unpenalised trials."""
    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    ok = [t.values for t in trials if t.values and t.values[0] < PENALTY]
    if not ok:
        return len(trials), None, None
    return len(trials), min(v[0] for v in ok), min(v[1] for v in ok)
