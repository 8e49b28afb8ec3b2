"""Robustness campaigns (SPEC §9): many plant variants x noise seeds x methods on Dask."""
