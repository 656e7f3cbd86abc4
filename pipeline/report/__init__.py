"""What a run shows people: the run's report, the Rerun recording, plots, videos and drawings.

- :mod:`pipeline.report.run_report`: ``runs/<scenario>/report.md``, every stage's figures read from its JSON
  artifacts (the SIP plan and the grid baseline side by side, the phase table against Section 6.3);
- :mod:`pipeline.report.recording`: the plan-versus-simulation Rerun recording;
- :mod:`pipeline.report.plots`: the audit's plots, the replay's force plot and video;
- :mod:`pipeline.report.render`: matplotlib drawings of postures (capsules and environment bodies).

Subpackages of ``pipeline`` have no re-exports: import every name from its module's full path.
"""
