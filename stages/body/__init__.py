"""Body models and skeletons in use: SMPL / SMPL-H / SMPL-X loading and forward kinematics
(``models``), joint-set mapping of clip records (``mapping``) and frame-rate resampling
(``resample``). A domain library: it imports neither the engine nor the CLI."""
