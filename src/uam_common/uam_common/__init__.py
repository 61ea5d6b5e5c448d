"""The ground of the UAM packages: pure modules (numpy only); ``uam_common.ros``: node shells."""
