"""The shell's allocator setting: applied on glibc, and the operator's own malloc tunables stand."""

import platform

import pytest

from tc_robot.shell.allocator import keep_freed_memory, user_chose_allocator

glibc = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")


@glibc
def test_the_thresholds_are_raised_on_glibc():
    assert keep_freed_memory({}) is True
    assert keep_freed_memory({"GLIBC_TUNABLES": "glibc.rtld.optional_static_tls=512"}) is True


@pytest.mark.parametrize(
    "env",
    [
        {"MALLOC_TRIM_THRESHOLD_": "131072"},
        {"MALLOC_MMAP_THRESHOLD_": "131072"},
        {"GLIBC_TUNABLES": "glibc.rtld.x=1:glibc.malloc.trim_threshold=131072"},
    ],
)
def test_an_operators_own_malloc_tunables_are_left_alone(env):
    assert user_chose_allocator(env)
    assert keep_freed_memory(env) is False
