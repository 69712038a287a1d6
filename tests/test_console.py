"""The C-level console: descriptors pointed elsewhere for a block (or for good), nothing left open."""

import os

import pytest

from flightval.console import c_output_to, point_at


def open_descriptors() -> list[str]:
    return sorted(os.listdir("/proc/self/fd"))


@pytest.mark.parametrize("target, descriptors, seen", [
    ("devnull", (1, 2), ("shown\n", "")),
    ("stderr", (1,), ("shown\n", "from C\n")),
], ids=["stdout and stderr to devnull", "stdout to stderr"])
def test_a_block_points_descriptors_elsewhere_and_leaves_nothing_open(capfd, target, descriptors, seen):
    before = open_descriptors()
    with c_output_to(target, descriptors):
        for descriptor in descriptors:
            os.write(descriptor, b"from C\n")
    os.write(1, b"shown\n")
    assert capfd.readouterr() == seen
    assert open_descriptors() == before


def test_pointing_for_good_closes_the_devnull_it_opened(capfd):
    descriptor = os.dup(1)
    before = open_descriptors()
    point_at("devnull", (descriptor,))
    assert open_descriptors() == before
    os.write(descriptor, b"into nothing\n")
    os.close(descriptor)
    assert capfd.readouterr().out == ""


def test_an_unknown_target_is_refused_and_the_descriptor_restored(capfd):
    before = open_descriptors()
    with pytest.raises(ValueError, match="unknown target 'printer'"):
        with c_output_to("printer"):
            pass
    os.write(1, b"still here\n")
    assert capfd.readouterr().out == "still here\n"
    assert open_descriptors() == before
