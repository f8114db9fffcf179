import pathlib

import pytest

import kestrel_gym

#: Envs whose 150 x 150 depth camera makes each step cost milliseconds.
LARGE = {"corridor-static", "corridor-static-continuous", "corridor-dynamic", "corridor-dynamic-shuffled"}

ALL_NAMES = kestrel_gym.env_names()
#: Every env but the 150 x 150 corridors, for the tests that step many times.
FAST_NAMES = [n for n in ALL_NAMES if n not in LARGE]

REPO_ROOT = pathlib.Path(__file__).resolve().parents[3]


@pytest.fixture(params=ALL_NAMES)
def any_name(request):
    return request.param
