"""topotorch.topology"""
