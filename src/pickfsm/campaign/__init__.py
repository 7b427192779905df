"""Campaigns: the papers' experiments as reproducible, parallel, resumable trial grids.

`spec` reads campaign files and derives each trial's seed; `trial` runs one trial
(in any worker); `runner` hands trials to a local process pool or to Ray; `store`
keeps one SQLite row per trial; `metrics`, `report` and `plots` turn the store
into the papers' tables.
"""
