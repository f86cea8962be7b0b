"""The analysis tests' stores: one synthetic study for the session, or a new store per test."""

from __future__ import annotations

import contextlib

import pytest
from mlflow import MlflowClient

from tests.analysis.tracked import CURVES, log_run, make_parent
from tests.conftest import compose_config, copy_of_new_store


@contextlib.contextmanager
def one_writer():
    """This process logs the synthetic runs one after another, alone: a new run's wait for another launch
    creating the same run at the same moment (the Tracker's LEASE_CONFIRM_S) has nobody to wait for."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("curiosity.run.tracker.LEASE_CONFIRM_S", 0.0)
        yield


@pytest.fixture(autouse=True)
def _one_writer():
    with one_writer():
        yield


@pytest.fixture(scope="session")
def study_store(tmp_path_factory, new_store_file):
    """One store for the session (building it is the slow part): the sweep parent and the CURVES runs. Its
    readers are one xdist group, so that one worker builds it once."""
    tmp = tmp_path_factory.mktemp("study")
    store = copy_of_new_store(new_store_file, tmp)
    params = {"env.game": "Pong,Breakout,Seaquest"}
    with one_writer():
        parent = make_parent(
            store, ["agent=curiosity,random,extrinsic,ext_int", "feat=rf,idf", "seed=0,1"], params, tmp
        )
        for (game, agent, feat, seed), values in CURVES.items():
            log_run(compose_config, store, game, agent, feat, seed, values, parent)
    return store, parent


@pytest.fixture
def client(store):
    return MlflowClient(store)
