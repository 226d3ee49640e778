"""kuatro/music"""
