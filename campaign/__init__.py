"""Dispersion campaigns: many in-process flights under dispersed parameters, on Dask distributed.

spec (the campaign file) -> sampling (one input set per flight) -> inputs (the inputs applied to
the vehicle file, the wind, the scenario) -> flight (one flight, one result row) -> engine (Dask:
batches of flights on the workers) -> store (Parquet part files, resume) -> report, envelope.
cli is vamex-campaign. docs/campaigns.md describes the file format and the guarantees.
"""
