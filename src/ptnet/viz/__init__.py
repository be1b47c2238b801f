"""ptnet.viz"""
