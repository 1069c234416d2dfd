"""pela"""
