"""battery-cosim: FMI co-simulation of safe, health-adaptive fast charging (Sattarzadeh et al.)."""
__version__ = "0.1.0"
