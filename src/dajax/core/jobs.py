"""Multi-process jobs (multi-controller JAX): joining one, and spreading a batch over it.

In a job, every process runs the same program and ``jax.distributed.initialize`` has
joined them; ``jax.devices()`` then lists every process's devices. dajax spreads a batch (the
gain sets of a sweep, the plants and noise keys of a robust objective) over all of them with a
sharding constraint inside the compiled program, and gathers what the host reads back with
one more, so that XLA's collectives (Gloo on CPU) move the data: every process then holds
the same results, and a reduction over the batch (a risk measure, a Jacobian's normal
equations) is computed over all of it. The same split serves one process with several
devices (XLA host devices, say, one per core). With one device ``spread`` and
``everywhere`` are the identity, so a one-device process computes exactly what it
computed without them.
"""

from __future__ import annotations

import functools
import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

#: The environment variables [`start_job`][dajax.start_job] reads for an argument not given.
JOB_ENVIRONMENT = {
    "coordinator_address": "DAJAX_COORDINATOR",
    "num_processes": "DAJAX_NUM_PROCESSES",
    "process_id": "DAJAX_PROCESS_ID",
}


def job_settings(coordinator_address=None, num_processes=None, process_id=None) -> dict:
    """The settings [`start_job`][dajax.start_job] would use.

    Each argument, else its environment variable (``JOB_ENVIRONMENT``), else None (left
    to JAX's detection).

    Args:
        coordinator_address: process 0's ``HOST:PORT``.
        num_processes: the number of processes, >= 1.
        process_id: this process's index, from 0 to ``num_processes - 1``.

    Returns:
        A dict with those three keys.

    Raises:
        ValueError: naming the argument or variable whose value is not an address, a
            count or an index below the count.
    """
    given = dict(
        coordinator_address=coordinator_address, num_processes=num_processes, process_id=process_id
    )
    settings, said = {}, {}
    for name, value in given.items():
        where = name
        if value is None and os.environ.get(JOB_ENVIRONMENT[name], "") != "":
            value, where = os.environ[JOB_ENVIRONMENT[name]], JOB_ENVIRONMENT[name]
        if value is not None and name != "coordinator_address":
            try:
                value = int(value)
            except (TypeError, ValueError):
                raise ValueError(f"{where} must be an integer, got {value!r}") from None
            if value < (1 if name == "num_processes" else 0):
                low = "at least 1" if name == "num_processes" else ">= 0"
                raise ValueError(f"{where} must be {low}, got {value}")
        if name == "coordinator_address" and value is not None:
            host, _, port = str(value).rpartition(":")
            if not host or not port.isdigit():
                raise ValueError(f"{where} must be HOST:PORT, got {value!r}")
        settings[name], said[name] = value, where
    n, i = settings["num_processes"], settings["process_id"]
    if n is not None and i is not None and i >= n:
        raise ValueError(
            f"{said['process_id']} {i} is not below {said['num_processes']} {n} (processes are "
            "numbered 0 to N - 1)"
        )
    return settings


def local_job_environment(num_processes: int, process_id: int, port: int) -> dict[str, str]:
    """The environment variables that make a process join a job on this machine.

    For tests and benchmarks: the process joins over 127.0.0.1 (the coordinator bound there
    too), with CPU devices only, when it calls [`start_job`][dajax.start_job].

    Args:
        num_processes: the number of processes in the job.
        process_id: this process's index.
        port: the coordinator's port.

    Returns:
        Variable name -> value.
    """
    address = f"127.0.0.1:{port}"
    return {
        JOB_ENVIRONMENT["coordinator_address"]: address,
        JOB_ENVIRONMENT["num_processes"]: str(num_processes),
        JOB_ENVIRONMENT["process_id"]: str(process_id),
        "JAX_COORDINATOR_BIND_ADDRESS": address,
        "JAX_PLATFORMS": "cpu",
    }


def start_job(
    coordinator_address: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    *,
    detect: bool = False,
    heartbeat_timeout: int | None = None,
) -> bool:
    """Join a multi-process job (``jax.distributed.initialize``), before anything else uses JAX.

    Each argument left None is read from its environment variable (``JOB_ENVIRONMENT``).
    When none is set anywhere, nothing happens unless ``detect``.

    Args:
        coordinator_address: process 0's ``HOST:PORT``, reachable from every process.
        num_processes: the number of processes, >= 1.
        process_id: this process's index, from 0 to ``num_processes - 1``.
        detect: with nothing set, let JAX detect the job from its cluster's environment
            (Slurm, Open MPI, ...).
        heartbeat_timeout: how long the job waits for a silent process before every process
            stops, s (default: JAX's).

    Returns:
        Whether this process is in a job of several.

    Raises:
        ValueError: naming the argument or variable whose value is not an address, a count
            or an index below the count.
    """
    settings = job_settings(coordinator_address, num_processes, process_id)
    if all(v is None for v in settings.values()) and not detect:
        return False
    if heartbeat_timeout is not None:
        settings["heartbeat_timeout_seconds"] = int(heartbeat_timeout)
    jax.distributed.initialize(**settings)
    return jax.process_count() > 1


def in_job() -> bool:
    """Whether this process is one of several in a job.

    Returns:
        True in a job of more than one process.
    """
    return jax.process_count() > 1


def is_lead() -> bool:
    """Whether this process is the job's process 0, the one that writes run folders.

    Returns:
        True for process 0, and outside a job.
    """
    return jax.process_index() == 0


@functools.cache
def _job_mesh(devices: tuple) -> Mesh:
    return Mesh(np.array(devices), ("batch",))


def _sharding(spec: PartitionSpec) -> NamedSharding:
    return NamedSharding(_job_mesh(tuple(jax.devices())), spec)


def _constrained(tree, spec: PartitionSpec):
    if jax.device_count() == 1:
        return tree
    sharding = _sharding(spec)
    return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, sharding), tree)


def spread(tree):
    """Inside a traced function: split ``tree``'s leaves along their batch axis over the devices.

    Over every device of the job (of this process, outside a job), so that each computes
    its part (unevenly when the batch does not divide: XLA pads). The identity with one
    device.

    Args:
        tree: a pytree whose leaves have a leading batch axis.

    Returns:
        ``tree`` under a sharding constraint.
    """
    return _constrained(tree, PartitionSpec("batch"))


def everywhere(tree):
    """Inside a traced function: gather ``tree``'s leaves whole onto every device of the job.

    What the host of each process reads back. The identity with one device.

    Args:
        tree: a pytree.

    Returns:
        ``tree`` under a replicating sharding constraint.
    """
    return _constrained(tree, PartitionSpec())


def replicated(tree, beside=()):
    """Outside a traced function: place ``tree``'s arrays whole on every device of the job.

    For a loop whose program splits its work over every device (``spread``) and feeds
    its outputs back in: started from these, its first call has the later calls' input
    shardings, and it compiles once. In a job every process must call it, together, with
    the same values.

    Args:
        tree: a pytree of arrays.
        beside: other arrays the program takes; if one of them or of ``tree`` is committed
            to other devices, ``tree`` is returned as it is (a program cannot mix them).

    Returns:
        ``tree`` replicated, or ``tree`` itself with one device.
    """
    if jax.device_count() == 1:
        return tree
    every = set(jax.devices())
    for x in jax.tree.leaves((tree, beside)):
        if isinstance(x, jax.Array) and x.committed and x.sharding.device_set != every:
            return tree
    return jax.device_put(tree, _sharding(PartitionSpec()))


def all_agree(text: str) -> bool:
    """Whether every process of the job passed the same ``text``.

    Every process gets the same answer, so that all of them can stop together. Every process
    must call it, in the same order.

    Args:
        text: this process's text.

    Returns:
        True when all agree, and outside a job.
    """
    if not in_job():
        return True
    import hashlib

    from jax.experimental import multihost_utils

    digest = np.frombuffer(hashlib.sha256(text.encode()).digest()[:8], np.int64)
    seen = np.asarray(multihost_utils.process_allgather(digest))
    return bool(np.all(seen == seen[0]))


def broadcast_text(text: str | None) -> str:
    """Process 0's ``text``, on every process of the job.

    Every process must call it, in the same order.

    Args:
        text: process 0's text; the others pass anything, e.g. None.

    Returns:
        Process 0's text; ``text`` itself outside a job.
    """
    if not in_job():
        return text
    from jax.experimental import multihost_utils

    data = np.frombuffer((text or "").encode(), np.uint8) if is_lead() else np.zeros(0, np.uint8)
    size = int(multihost_utils.broadcast_one_to_all(np.int64(data.size)))
    padded = np.zeros(size, np.uint8)
    padded[: min(size, data.size)] = data[:size]
    return bytes(np.asarray(multihost_utils.broadcast_one_to_all(padded))).decode()
