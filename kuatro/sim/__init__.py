"""kuatro/sim"""
