"""Graph launcher, bag recorder/replayer, experiments, analysis and the ``twin`` CLI."""
