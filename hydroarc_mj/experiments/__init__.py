"""Many runs: the one executor (serial, threads, Dask), the paper study, sweeps, tuning and the
comparison. Imports only the layers below it."""
