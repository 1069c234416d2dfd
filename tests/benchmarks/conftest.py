import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture
def bench(request: pytest.FixtureRequest):
    """A ``reporting.BenchReport`` named after the test; end the test with ``bench.finish()``."""
    from reporting import BenchReport

    return BenchReport(request.node.name.removeprefix("test_"))
