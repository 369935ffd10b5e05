# Bundled mission files (docs/schemas.md, "Mission file"), installed as pfep_graph.datasets.missions.
