import os
import sibling
import nosuchmodule_depcheck_py
print(os.path.exists("@ABSENT@/py-here"), sibling)
