"""lclaa"""
