"""The thesis's experiment grid and its reproduction.

`grid` names the experiments and the presets, `run` runs them (collect, train, evaluate) and
decides which finished results are reused, `rl_baseline` sets the MAPPO baselines (`imitation.mappo`)
beside them, `probes` holds the studies beyond a grid cell (scaling, responses), `report` and
`rl_report` write the Markdown report and `stats` gives the confidence intervals over seeds. Every
seed they draw rows from comes from `imitation.seeds`.
"""
