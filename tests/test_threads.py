import pytest
import torch

from emodiffusion.threads import available_cores, check_threads, default_threads, use_threads


def test_default_threads_follow_the_free_cores():
    assert default_threads(cores=2, load=0.0) == 2
    assert default_threads(cores=2, load=0.7) == 1      # a core mostly busy: one thread
    assert default_threads(cores=2, load=6.0) == 1      # overloaded: at least one
    assert default_threads(cores=16, load=3.2) == 13
    assert default_threads(cores=4, load=-1.0) == 4     # never more than the cores
    assert 1 <= default_threads() <= available_cores()


def test_requested_threads_are_checked():
    assert check_threads(2, cores=2) == 2
    for bad in (0, 3, 1.5):
        with pytest.raises(ValueError, match=r"--threads must be an integer in 1\.\.2"):
            check_threads(bad, cores=2)


def test_use_threads_sets_torch():
    before = torch.get_num_threads()
    try:
        assert use_threads(1) == 1 and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
