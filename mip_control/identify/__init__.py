"""``mip identify``: the DC motor of document 000, section 4.2, identified from an experiment.

- :mod:`~mip_control.identify.prbs`: the PRBS input;
- :mod:`~mip_control.identify.fit`: the output-error prediction error method;
- :mod:`~mip_control.identify.data`: experiments from bags;
- :mod:`~mip_control.identify.report`: the fits beside (4.14) and section 4.2;
- :mod:`~mip_control.ros.identify_experiment`: a PRBS run on the held simulator (ROS);
- :mod:`~mip_control.cli.identify`: the subcommand.
"""
