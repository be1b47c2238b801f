"""ptnet.losses"""
