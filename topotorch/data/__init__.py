"""topotorch.data"""
