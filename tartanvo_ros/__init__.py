"""tartanvo_ros"""
