"""topotorch.lowlevel"""
