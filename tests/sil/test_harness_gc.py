"""The SIL harness freezes what exists before a run, so a collection during it walks only the run's own
objects, and it measures every collection.

`HarnessGc.frozen` is the permanent generation's size at the last freeze. A frozen object that is freed
later leaves it (another thread of the pytest process freed 2 between the freeze and the read in a CI run),
so a later `gc.get_freeze_count()` is at most `frozen`, not equal to it."""

import gc

from sim_hil.sil.harness_gc import HarnessGc


def test_a_run_freezes_the_existing_objects_and_measures_each_collection():
    before = [[i] for i in range(50_000)]  # tracked containers, as pytest holds many
    hgc = HarnessGc()
    hgc.start()
    try:
        assert hgc.frozen >= len(before)
        assert len(before) <= gc.get_freeze_count() <= hgc.frozen
        gc.collect()
        assert hgc.collections >= 1
        assert hgc.longest_full_s > 0.0
        assert hgc.longest_s >= hgc.longest_full_s
        later = [[i] for i in range(10_000)]  # what the run keeps
        hgc.refreeze()
        assert hgc.frozen >= len(before) + len(later)
        assert len(before) + len(later) <= gc.get_freeze_count() <= hgc.frozen
    finally:
        hgc.stop()
    assert gc.get_freeze_count() == 0
    collections = hgc.collections
    gc.collect()
    assert hgc.collections == collections  # stopped: no longer measured
