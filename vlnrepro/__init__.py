"""vlnrepro: replication of 'Bridging the Gap Between Learning in Discrete and Continuous Environments for VLN'."""

__version__ = "0.1.0"
