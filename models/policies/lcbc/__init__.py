"""lcbc"""
