"""kuatro/commands"""
