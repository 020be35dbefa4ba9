"""The thesis's experiment grid and its reproduction.

`grid` names the experiments and the presets, `run` runs them (collect, train, evaluate), `probes`
holds the studies beyond a grid cell (scaling, responses) and `report` writes the Markdown report.
"""
