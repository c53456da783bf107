import os
import sibling
import nosuchmodule_depcheck_py
print(os.path.exists("/usr/share/nothing/py-here"), sibling)
