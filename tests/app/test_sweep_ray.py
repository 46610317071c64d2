"""Local process pool and a real local Ray instance give identical result files.

Ray starts once for the module (``ray.init(num_cpus=2, include_dashboard=False)``);
the sweep CLI's ``--ray`` then runs on it.
"""

import os
from pathlib import Path

import pytest
import ray

from app.cli import main

SPEC = """
[sweep]
design = "grid"
participants = 1
repeats = 1
chunk = 1
[dimensions]
"TSFM.beta_t" = { values = [0.15, 0.3] }
"""
ROOT = Path(__file__).resolve().parents[2]
# Real simulations on a machine shared by many: generous bounds (the fixture runs first).
pytestmark = pytest.mark.timeout(1500)


@pytest.fixture(scope="module")
def local_ray():
    os.environ.setdefault("PYTHONPATH", str(ROOT))
    # Ray waits a fixed 30 s for its raylet to register; on a machine loaded by other
    # people's work that can run out, so start-up is tried up to three times.
    for attempt in range(3):
        try:
            # address="local": test_sweep_cluster.py's ``ray start`` leaves its address in
            # Ray's temp dir, and a bare ray.init() would try to join that stopped cluster.
            ray.init(address="local", num_cpus=2, include_dashboard=False,
                     logging_level="warning", log_to_driver=False,
                     runtime_env={"env_vars": {"PYTHONPATH": str(ROOT)}})
            break
        except Exception:
            ray.shutdown()
            if attempt == 2:
                raise
    yield
    ray.shutdown()


def test_local_pool_and_ray_write_identical_result_files(local_ray, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    pool, on_ray = tmp_path / "pool", tmp_path / "ray"
    assert main(["sweep", str(spec), "--out", str(pool), "--workers", "2", "--no-report"]) == 0
    assert main(["sweep", str(spec), "--out", str(on_ray), "--ray", "--no-report"]) == 0
    assert ray.is_initialized()  # the CLI used the running instance and left it running
    for name in ("trials.parquet", "points.parquet"):
        assert (pool / name).read_bytes() == (on_ray / name).read_bytes(), name
    parts = sorted(p.name for p in (pool / "parts").iterdir())
    assert parts == sorted(p.name for p in (on_ray / "parts").iterdir())
    for name in parts:
        assert (pool / "parts" / name).read_bytes() == (on_ray / "parts" / name).read_bytes()
