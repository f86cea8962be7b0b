"""curiosity/study/cores.py: a machine's cores split between the parallel jobs."""

from __future__ import annotations

from omegaconf import OmegaConf

from curiosity.study.cores import cpu_share


def test_cpu_share_splits_cores_between_parallel_jobs():
    joblib = "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"
    assert cpu_share(OmegaConf.create({"_target_": joblib, "n_jobs": -1}), 16) == 1
    assert cpu_share(OmegaConf.create({"_target_": joblib, "n_jobs": 4}), 16) == 4
    assert cpu_share(OmegaConf.create({"_target_": joblib, "n_jobs": -2}), 16) == 1
    ray = {"_target_": "hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher", "ray": {"remote": {"num_cpus": 3}}}
    assert cpu_share(OmegaConf.create(ray), 16) == 3
    assert (
        cpu_share(OmegaConf.create({"_target_": "hydra._internal.core_plugins.basic_launcher.BasicLauncher"}), 16) == 16
    )
