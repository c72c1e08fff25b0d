"""``mip identify``: the DC motor of document 000, section 4.2, and the whole robot, identified
from experiments.

- :mod:`~mip_control.identify.prbs`: the PRBS input;
- :mod:`~mip_control.identify.fit`: the output-error prediction error method;
- :mod:`~mip_control.identify.data`: experiments from bags;
- :mod:`~mip_control.identify.report`: the fits beside (4.14) and section 4.2;
- :mod:`~mip_control.ros.identify_experiment`: a PRBS run on the held simulator (ROS);
- :mod:`~mip_control.identify.experiments`: the whole robot's experiments (rig, input, fit);
- :mod:`~mip_control.identify.body`, :mod:`~mip_control.identify.friction`: their fits;
- :mod:`~mip_control.identify.robot`: the identified parameters and their params file;
- :mod:`~mip_control.identify.estimate`: values with intervals;
- :mod:`~mip_control.ros.rig_experiment`: an experiment on plant_sim's rigs (ROS);
- :mod:`~mip_control.cli.identify`: the subcommand.
"""
