"""Compute kernels shared by the perception models: selective scan, spconv CPU patch."""
