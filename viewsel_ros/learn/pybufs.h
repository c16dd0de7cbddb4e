/* The argument buffers of the compiled kernels (smo_loop.c, forest_node.c): each one C-contiguous,
 * of the byte size the kernel computes from its shape arguments, released together. */
#ifndef VIEWSEL_PYBUFS_H
#define VIEWSEL_PYBUFS_H

#include <Python.h>

#define PYBUFS_MAX 24

typedef struct {
    Py_buffer view[PYBUFS_MAX];
    int n;
    const char *func; /* "module.function", for the error messages */
} pybufs;

/* The data of ``obj`` (``nbytes`` bytes), or NULL with a Python error set. */
static void *pybufs_get(pybufs *bs, PyObject *obj, int writable, Py_ssize_t nbytes, const char *name)
{
    if (bs->n >= PYBUFS_MAX) {
        PyErr_Format(PyExc_RuntimeError, "%s: more than %d buffers", bs->func, PYBUFS_MAX);
        return NULL;
    }
    Py_buffer *v = &bs->view[bs->n];
    if (PyObject_GetBuffer(obj, v, (writable ? PyBUF_WRITABLE : PyBUF_SIMPLE) | PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    bs->n++;
    if (v->len != nbytes) {
        PyErr_Format(PyExc_ValueError, "%s: %s has %zd bytes, expected %zd", bs->func, name, v->len, nbytes);
        return NULL;
    }
    return v->buf;
}

static void pybufs_release(pybufs *bs)
{
    while (bs->n > 0)
        PyBuffer_Release(&bs->view[--bs->n]);
}

#endif
