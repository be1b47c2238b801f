"""Batches drawn ahead on a background thread (:mod:`ptnet.data.prefetch`): the plain loader's
batches in its order, an error raised where its batch would have come, and an abandoned
iterator's thread stopped."""

from __future__ import annotations

import gc

import pytest
import torch
from torch.utils.data import Dataset

from ptnet.data.prefetch import PUT_TIMEOUT, PrefetchedBatches, PrefetchingLoader


class Squares(Dataset):
    """Item i is ``[i, i * i]``; item ``broken`` raises."""

    def __init__(self, size: int, broken: int | None = None):
        self.size, self.broken = size, broken

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, index: int) -> torch.Tensor:
        if index == self.broken:
            raise OSError(f"sample {index}: truncated row")
        return torch.tensor([index, index * index])


@pytest.mark.parametrize("prefetch", [0, 1, 3])
def test_the_batches_and_their_order_are_the_plain_loaders(prefetch):
    loader = PrefetchingLoader(Squares(10), batch_size=3, shuffle=False, prefetch=prefetch)
    assert isinstance(iter(loader), PrefetchedBatches) == (prefetch > 0)
    plain = torch.utils.data.DataLoader(Squares(10), batch_size=3, shuffle=False)
    for _ in range(2):  # a second epoch starts a new thread
        got = list(loader)
        assert len(got) == len(plain) == 4
        for a, b in zip(got, plain, strict=True):
            assert torch.equal(a, b)


def test_an_error_while_drawing_is_raised_where_its_batch_would_come():
    batches = iter(PrefetchingLoader(Squares(10, broken=4), batch_size=2, prefetch=2))
    assert torch.equal(next(batches), torch.tensor([[0, 0], [1, 1]]))
    assert torch.equal(next(batches), torch.tensor([[2, 4], [3, 9]]))
    with pytest.raises(OSError, match="sample 4: truncated row"):
        next(batches)
    with pytest.raises(StopIteration):
        next(batches)


def test_an_abandoned_iterator_stops_its_thread():
    batches = iter(PrefetchingLoader(Squares(1000), batch_size=1, prefetch=2))
    assert batches._thread.ident is None  # nothing drawn before the first request
    next(batches)
    thread = batches._thread
    assert thread.is_alive()  # blocked on the full queue
    batches.close()
    thread.join(timeout=10 * PUT_TIMEOUT + 1.0)
    assert not thread.is_alive()

    dropped = iter(PrefetchingLoader(Squares(1000), batch_size=1, prefetch=2))
    next(dropped)
    thread = dropped._thread
    del dropped  # collected: the thread holds no reference to its iterator
    gc.collect()
    thread.join(timeout=10 * PUT_TIMEOUT + 1.0)
    assert not thread.is_alive()


def test_a_bad_depth_names_the_setting():
    for bad in (-1, 0.5, True, float("nan")):
        with pytest.raises(ValueError, match="data.prefetch_batches must be a batch count"):
            PrefetchingLoader(Squares(3), prefetch=bad)


def test_worker_processes_prefetch_themselves():
    loader = PrefetchingLoader(Squares(4), batch_size=2, num_workers=1, prefetch=2)
    assert not isinstance(iter(loader), PrefetchedBatches)


class EpochOrder(torch.utils.data.Sampler):
    """Yields the epoch it was set to, read when its iteration starts (as a seeded shuffle
    reads it)."""

    def __init__(self):
        self.epoch = 0

    def __iter__(self):
        yield from [self.epoch] * 3

    def __len__(self) -> int:
        return 3


def test_the_sampler_is_read_at_the_first_request_not_at_iter():
    """Lightning may set the sampler's epoch after ``iter(loader)``: the batches are those of
    the epoch set before the first ``next``, as with the plain loader."""
    sampler = EpochOrder()
    loader = PrefetchingLoader(Squares(10), sampler=sampler, batch_size=None, prefetch=2)
    batches = iter(loader)
    sampler.epoch = 2
    assert [batch.tolist() for batch in batches] == [[2, 4]] * 3
