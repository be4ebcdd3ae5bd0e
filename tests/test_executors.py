"""The Dask path: a real LocalCluster of 2 worker processes gives the same table, bit for bit, as the
in-process run, whatever the chunking, and survives a worker killed mid-sweep."""

import os
import signal

import pytest

from accplat import config, executors, store
from accplat.kinds import KINDS

distributed = pytest.importorskip("distributed")

RAW = {"kind": "collision_boundary", "model": {"vehicles": 4}, "leader": {"profile": "brake-to-stop", "v0": 20.0},
       "numerics": {"duration": 60.0},
       "sweep": {"column_start": 0.5, "column_stop": 3.0, "column_num": 6, "row_min": 0.0, "row_max": 1.5,
                 "scan_step": 0.1, "resolution": 0.02}}


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def table_hash(exp, executor=None):
    if executor is None:
        table, _ = KINDS[exp.kind].run(exp)
    else:
        with executors.use(executor):
            table, _ = KINDS[exp.kind].run(exp)
    return store.data_sha256(table)


@pytest.mark.slow
def test_local_cluster_gives_the_in_process_table_bit_for_bit(client):
    exp = config.resolve(RAW, "dask")
    here = table_hash(exp)
    assert table_hash(exp, executors.DaskExecutor(client, chunk=7)) == here
    assert table_hash(exp, executors.DaskExecutor(client, chunk=64)) == here


@pytest.mark.slow
def test_local_cluster_gives_a_noisy_ensembles_table_bit_for_bit(client):
    """Every random number is a function of (seed, member, vehicle, step, stream): workers elsewhere, chunked
    otherwise, draw the same noise."""
    exp = config.resolve({**RAW, "noise": {"seed": 5, "sigma_a": 0.2, "sigma_headway": 0.3, "tau_c": 0.5},
                          "sweep": {**RAW["sweep"], "members": 3}}, "dask")
    here = table_hash(exp)
    assert table_hash(exp, executors.DaskExecutor(client, chunk=7)) == here


def test_a_worker_killed_mid_sweep_costs_a_retry_not_the_sweep(client):
    exp = config.resolve(RAW, "dask")
    here = table_hash(exp)
    killed = []

    def kill_one_worker(done, total):
        if not killed and done >= 1:
            pid = next(iter(client.run(os.getpid).values()))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    assert table_hash(exp, executors.DaskExecutor(client, chunk=4, on_chunk=kill_one_worker)) == here
    assert killed
    client.wait_for_workers(2, timeout=60)


def test_unreachable_scheduler_is_a_clean_error():
    with pytest.raises(config.ConfigError, match="cannot connect"):
        with executors.dask_cluster("tcp://127.0.0.1:9", timeout=2):
            pass
