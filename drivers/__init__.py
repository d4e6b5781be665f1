"""Backend plugins (installed as ieap_rt.drivers): sim, and the rig drivers."""
