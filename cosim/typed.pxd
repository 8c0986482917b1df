# C declarations of cosim/typed.py (Cython pure-Python mode, see cosim/compiled.py)
cdef class Typed:
    pass
