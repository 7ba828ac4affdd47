/* The plant FMU's bridge to the Python interpreter (plant_fmu/fmi2/README.md).
 *
 * This small library is the only code of the FMU that uses the Python C API. The FMU's main
 * library (fmi2.c) opens it with dlopen only after making sure that a libpython is loaded into the
 * process with global symbols, so this library's undefined Python symbols resolve against the
 * interpreter the host already runs (an fmpy script, a notebook) or the one fmi2.c loaded (a C
 * host). It is built against the headers of the Python the FMU was built with.
 *
 * Every function takes the GIL for itself (PyGILState_Ensure) and gives it back before returning:
 * the host may call from any thread, with or without the GIL. Nothing here runs at library load or
 * unload, and the interpreter is never finalised by the FMU: the host owns its interpreter, and one
 * that the FMU started lives until the process exits.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>
#include <stdio.h>

#include "bridge.h"

#define EXPORT __attribute__((visibility("default")))

/* The pending Python exception as one line "Type: message" in err (and cleared). */
static void fetch_error(char *err, size_t n)
{
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    const char *tname = type ? ((PyTypeObject *)type)->tp_name : "error";
    PyObject *s = value ? PyObject_Str(value) : NULL;
    const char *msg = s ? PyUnicode_AsUTF8(s) : NULL;
    if (!msg) PyErr_Clear();
    if (msg && *msg)
        snprintf(err, n, "%s: %s", tname, msg);
    else
        snprintf(err, n, "%s", tname);
    Py_XDECREF(s);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
}

EXPORT int epb_start(const char *python_executable, char *err, size_t n)
{
    if (Py_IsInitialized())
        return 0;
    /* A host without an interpreter (a C importer): start one that sees the environment the FMU
     * was built in (python_executable is that environment's interpreter, so site-packages of a
     * virtual environment are found), without taking over the host's signal handlers. */
    PyConfig config;
    PyConfig_InitPythonConfig(&config);
    config.install_signal_handlers = 0;
    config.parse_argv = 0;
    PyStatus st = PyConfig_SetBytesString(&config, &config.program_name, python_executable);
    if (!PyStatus_Exception(st))
        st = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    if (PyStatus_Exception(st)) {
        snprintf(err, n, "cannot start the Python interpreter (%s): %s", python_executable,
                 st.err_msg ? st.err_msg : "unknown error");
        return -1;
    }
    PyEval_SaveThread(); /* release the GIL: every later call takes it with PyGILState_Ensure */
    return 0;
}

EXPORT void *epb_load(const char *resources, const char *boot_module, const long layout[4],
                      void **kernel, char *err, size_t n)
{
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *boot = NULL, *mod = NULL, *addr = NULL, *lay = NULL;
    PyObject *sys_path = PySys_GetObject("path"); /* borrowed */
    PyObject *res = PyUnicode_FromString(resources);
    if (!res || !sys_path) goto fail;
    /* resources/ is on sys.path only while the boot module is imported: importers may unpack the
     * FMU into a new folder every time (fmpy's simulate_fmu does), and sys.path must not grow. */
    int have = PySequence_Contains(sys_path, res);
    if (have < 0) goto fail;
    if (!have && PyList_Insert(sys_path, 0, res) < 0) goto fail;
    boot = PyImport_ImportModule(boot_module);
    if (!have) {
        PyObject *et, *ev, *tb;
        PyErr_Fetch(&et, &ev, &tb);
        Py_ssize_t i = PySequence_Index(sys_path, res);
        if (i >= 0) PySequence_DelItem(sys_path, i);
        PyErr_Clear();
        PyErr_Restore(et, ev, tb);
    }
    if (!boot) goto fail;
    mod = PyObject_CallMethod(boot, "load", "(O)", res);
    if (!mod) goto fail;
    lay = PyObject_GetAttrString(mod, "LAYOUT");
    if (!lay) goto fail;
    long got[4];
    if (!PyArg_ParseTuple(lay, "llll", &got[0], &got[1], &got[2], &got[3])) goto fail;
    if (memcmp(got, layout, sizeof(got)) != 0) {
        snprintf(err, n, "the FMU's Python part has layout (%ld, %ld, %ld, %ld), its C part was built "
                 "for (%ld, %ld, %ld, %ld): a broken build", got[0], got[1], got[2], got[3],
                 layout[0], layout[1], layout[2], layout[3]);
        Py_CLEAR(mod);
        goto done;
    }
    addr = PyObject_CallMethod(mod, "kernel_address", NULL);
    if (!addr) goto fail;
    *kernel = PyLong_AsVoidPtr(addr);
    if (PyErr_Occurred()) goto fail;
    goto done;
fail:
    fetch_error(err, n);
    Py_CLEAR(mod);
done:
    Py_XDECREF(addr);
    Py_XDECREF(lay);
    Py_XDECREF(boot);
    Py_XDECREF(res);
    PyGILState_Release(g);
    return mod;
}

static PyObject *values_tuple(const double *values, int count)
{
    PyObject *t = PyTuple_New(count);
    if (!t) return NULL;
    for (int i = 0; i < count; i++) {
        PyObject *f = PyFloat_FromDouble(values[i]);
        if (!f) { Py_DECREF(t); return NULL; }
        PyTuple_SET_ITEM(t, i, f);
    }
    return t;
}

EXPORT void *epb_new_plant(void *module, const double *values, int count, epb_plant *out,
                           char *err, size_t n)
{
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *plant = NULL, *ret = NULL;
    PyObject *vals = values_tuple(values, count);
    if (!vals) goto fail;
    ret = PyObject_CallMethod((PyObject *)module, "new_plant", "(O)", vals);
    if (!ret) goto fail;
    unsigned long long x, prm, ug, rg, coef, work, outp;
    Py_ssize_t nu, nr;
    if (!PyArg_ParseTuple(ret, "OKKKnKnKddKK", &plant, &x, &prm, &ug, &nu, &rg, &nr, &coef,
                          &out->p_ref, &out->T_ref, &work, &outp))
        goto fail;
    Py_INCREF(plant);
    out->x = (double *)(uintptr_t)x;
    out->prm = (double *)(uintptr_t)prm;
    out->ug = (double *)(uintptr_t)ug;
    out->nu = (long long)nu;
    out->rg = (double *)(uintptr_t)rg;
    out->nr = (long long)nr;
    out->coef = (double *)(uintptr_t)coef;
    out->work = (double *)(uintptr_t)work;
    out->out = (double *)(uintptr_t)outp;
    goto done;
fail:
    fetch_error(err, n);
    plant = NULL;
done:
    Py_XDECREF(ret);
    Py_XDECREF(vals);
    PyGILState_Release(g);
    return plant;
}

EXPORT int epb_validate(void *module, const double *values, int count, char *err, size_t n)
{
    PyGILState_STATE g = PyGILState_Ensure();
    int rc = 0;
    PyObject *vals = values_tuple(values, count);
    PyObject *ret = vals ? PyObject_CallMethod((PyObject *)module, "validate", "(O)", vals) : NULL;
    if (!ret) {
        fetch_error(err, n);
        rc = -1;
    }
    Py_XDECREF(ret);
    Py_XDECREF(vals);
    PyGILState_Release(g);
    return rc;
}

EXPORT void epb_release(void *object)
{
    if (!object) return;
    PyGILState_STATE g = PyGILState_Ensure();
    Py_DECREF((PyObject *)object);
    PyGILState_Release(g);
}
