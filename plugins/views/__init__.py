"""plugins/views"""
