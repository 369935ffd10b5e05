"""Analyses: the report's studies and everything run end to end.

* :mod:`.budget`: the no-tracking error budget (Section 5.1, Table 5-1) and the
  experiments that explain its differences;
* :mod:`.simulate`: the flight simulator (seeded flights with known truth);
* :mod:`.mismatch`: the mismatch truth of the simulator, richer than any estimation case;
* :mod:`.studies`: the report's studies of Sections 5 and 6 (numbers, figures, the rows
  beside the report's), as independent jobs;
* :mod:`.reproduction`: the reproduction report (every published number beside ours);
* :mod:`.reconstruction_outputs`: the files of a reconstruction, and its errors against a
  simulated truth;
* :mod:`.montecarlo`: Monte Carlo validation on Dask;
* :mod:`.main_job`: the main job, ``pfep-graph run``, and its sections;
* :mod:`.tdm_interchange`: radar data of flight files in and out as CCSDS TDM;
* :mod:`.dask_cluster`: the Dask client of the independent jobs.

May import: every layer below (output, estimation, factors, model, data, physics, base);
not the CLI. Inside the layer the imports run one way: budget < studies < reproduction <
main_job, mismatch < simulate, simulate and reconstruction_outputs < montecarlo, main_job.
"""
