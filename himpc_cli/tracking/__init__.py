"""The closed-loop tracking experiment behind ``himpc track`` (paper IV-A-2, Table II,
Figs. 3-4): controller construction from a model's lineage, the loop on a backend, the
MCAP run log, the Table II metrics and the figures.

Modules:
    config   -- ControllerConfig (group ``controller``), TrackSettings
    setup    -- robot/noise from the model lineage, ControlModels, the controller
    loop     -- run_track_loop: approach + tracking at the control period -> RunRecord
    runlog   -- run_log_mcap: one message per step on /reference, /tip, ... (JSON)
    foxglove -- the run log's Foxglove channels: /tf, /scene, /scene/reference, /log
    metrics  -- compute_metrics and the Table II tables
    figures  -- path_figure (Fig. 3 style) and uncertainty_figure (Fig. 4 style)
"""
