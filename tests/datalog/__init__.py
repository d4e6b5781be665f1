"""Tests of ieap_rt.datalog."""
