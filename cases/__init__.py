"""The validation cases' scenes and measurements, shared by tests/ (which assert their bounds)
and benchmarks/ (which print their figures for the manual): each module builds one case's scene
from its few parameters, runs it and measures it as its reference measured the experiment.

- `tsim.cases.tank`: still water in a walled tank (mass, level, pressure, packing);
- `tsim.cases.flume`: a piston wavemaker's solitary wave read as it travels down a flume;
- `tsim.cases.lobovsky`: Lobovsky et al.'s (2014) dam break and its impact sensors;
- `tsim.cases.ramp`: still water over a terrain ramp (level, mass, the ground's load);
- `tsim.cases.structures`: still water's loads on a column and a submerged block.
"""
