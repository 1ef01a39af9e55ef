# host/: the `lancio` workstation CLI. Its first commands arrive with issue 3 (upload, start, run, inspect).
