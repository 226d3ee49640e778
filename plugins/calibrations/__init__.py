"""plugins/calibrations"""
