"""Shared memory between the run's processes: the ring of samples and the statistics read from it.

This layer sits below both the loop (:mod:`ieap_rt.rt`) and the recorder (:mod:`ieap_rt.datalog`):
it imports neither, so each of them imports only downwards.
"""
