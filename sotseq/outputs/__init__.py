"""What a run writes and how it leaves sotseq.

- :mod:`~sotseq.outputs.run`: the run folder (schedule.json, trajectory.npz, report.json, figures);
- :mod:`~sotseq.outputs.plots`, :mod:`~sotseq.outputs.report`, :mod:`~sotseq.outputs.replay`:
  figures, report.html, the MeshCat replay;
- :mod:`~sotseq.outputs.export`, :mod:`~sotseq.outputs.rosbag`: CSV, JointTrajectory, rosbag2;
- :mod:`~sotseq.outputs.browser`: headless Chromium for the HTML outputs.
"""
