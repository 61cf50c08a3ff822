"""Shared test configuration: test helpers on sys.path, optional-tool fixtures, a private cache."""

import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))


# -- optional tools: request the fixture, get the tool or a skip that says why ----------------


@pytest.fixture(scope="session")
def requires_cc() -> str:
    """The C compiler command (darcgen.build.compiler.find_compiler), or skip the test."""
    from darcgen.build.compiler import find_compiler

    cc = find_compiler()
    if cc is None:
        pytest.skip("no C compiler found (set CC or install gcc/clang)")
    return cc


@pytest.fixture(scope="module", params=["gcc", "clang"])
def cc(request) -> str:
    """Each of gcc and clang in turn (the C backend's contract names both), or skip."""
    path = shutil.which(request.param)
    if path is None:
        pytest.skip(f"{request.param} is not installed")
    return path


@pytest.fixture(scope="session")
def requires_clang() -> str:
    """Path of clang, or skip the test."""
    path = shutil.which("clang")
    if path is None:
        pytest.skip("clang is not installed")
    return path


@pytest.fixture(scope="session")
def requires_arm() -> str:
    """arm-none-eabi-gcc, or skip the test."""
    from darcgen.build.footprint import find_arm_cc

    cc = find_arm_cc()
    if cc is None:
        pytest.skip("arm-none-eabi-gcc not installed (Debian: gcc-arm-none-eabi)")
    return cc


@pytest.fixture(scope="session", autouse=True)
def _darcgen_cache(tmp_path_factory: pytest.TempPathFactory):
    """Keep compiled libraries of the test run out of the user's ~/.cache/darcgen."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DARCGEN_CACHE", str(tmp_path_factory.mktemp("darcgen-cache")))
        yield
