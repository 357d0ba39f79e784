"""topotorch.highlevel"""
