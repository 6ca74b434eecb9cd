"""Worker processes for the batch jobs (gallery matching, expression-set generation): one rule for
how they start, so every caller gets the same behaviour on every platform."""

import multiprocessing


def pool_context():
    """fork where the platform has it (the workers inherit the parent's data, no pickling); spawn elsewhere."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")
