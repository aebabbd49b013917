"""The SIL harness freezes what exists before a run, so a collection during it walks only the run's own
objects, and it measures every collection."""

import gc

from sim_hil.sil.harness_gc import HarnessGc


def test_a_run_freezes_the_existing_objects_and_measures_each_collection():
    before = [[i] for i in range(50_000)]  # tracked containers, as pytest holds many
    hgc = HarnessGc()
    hgc.start()
    try:
        assert gc.get_freeze_count() >= len(before)
        assert hgc.frozen == gc.get_freeze_count()
        gc.collect()
        assert hgc.collections >= 1
        assert hgc.longest_full_s > 0.0
        assert hgc.longest_s >= hgc.longest_full_s
        later = [[i] for i in range(10_000)]  # what the run keeps
        hgc.refreeze()
        assert gc.get_freeze_count() >= len(before) + len(later)
        assert hgc.frozen == gc.get_freeze_count()
    finally:
        hgc.stop()
    assert gc.get_freeze_count() == 0
    collections = hgc.collections
    gc.collect()
    assert hgc.collections == collections  # stopped: no longer measured
