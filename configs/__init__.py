"""Shipped configuration files; installed as the package data of ``ieap_rt.configs``."""
