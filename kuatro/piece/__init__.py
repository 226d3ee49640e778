"""kuatro/piece"""
