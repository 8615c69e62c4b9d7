/* The stepping kernel's row room (included by stepper.c).
 *
 * row(t): the recorded Float64 outputs of every block read now and written as results.csv's
 * row, "t,v,v,...\n", each value as Python's repr writes it (PyOS_double_to_string 'r',
 * what float.__repr__ calls); None where a read fails or a value is not finite (the master's
 * Python recorder then reads again and says which). */

/* Every block's recorded outputs read into rec_vals: how many values the row has (the time
 * and theirs), or 0 where a read failed or a sum is not finite. */
static size_t read_recorded(tmr_plan *plan)
{
    size_t n = 1;
    for (size_t i = 0; i < plan->n_blocks; i++) {
        tmr_block *b = &plan->blocks[i];
        if (!b->n_rec)
            continue;
        int rc = b->fmi3 ? b->get_f64(b->component, b->rec_vrs, b->n_rec, b->rec_vals,
                                      b->n_rec)
                         : b->get_real(b->component, b->rec_vrs, b->n_rec, b->rec_vals);
        double sum = 0.0;
        for (size_t j = 0; j < b->n_rec; j++)
            sum += b->rec_vals[j];
        if (rc > 1 || !isfinite(sum))
            return 0;
        n += b->n_rec;
    }
    return n;
}

/* The row of t and the n - 1 values read, comma-separated, a newline at the end. */
static PyObject *format_row(const tmr_plan *plan, double t, size_t n)
{
    size_t cap = 32 * n + 2, used = 0;
    char *text = PyMem_Malloc(cap);
    if (!text)
        return PyErr_NoMemory();
    for (size_t i = 0, b = 0, j = 0; i < n; i++) {
        double v = t;
        if (i) {  /* the next recorded value, block after block */
            while (j >= plan->blocks[b].n_rec) {
                b++;
                j = 0;
            }
            v = plan->blocks[b].rec_vals[j++];
        }
        char *r = PyOS_double_to_string(v, 'r', 0, Py_DTSF_ADD_DOT_0, NULL);
        if (!r) {
            PyMem_Free(text);
            return NULL;
        }
        size_t len = strlen(r);
        if (used + len + 2 > cap) {
            char *grown = PyMem_Realloc(text, cap = 2 * (used + len + 2));
            if (!grown) {
                PyMem_Free(r);
                PyMem_Free(text);
                return PyErr_NoMemory();
            }
            text = grown;
        }
        memcpy(text + used, r, len);
        used += len;
        text[used++] = i + 1 < n ? ',' : '\n';
        PyMem_Free(r);
    }
    PyObject *row = PyUnicode_FromStringAndSize(text, (Py_ssize_t)used);
    PyMem_Free(text);
    return row;
}

static PyObject *kernel_row(Kernel *self, PyObject *const *args, Py_ssize_t nargs)
{
    tmr_plan *plan = self->plan;
    if (nargs != 1 || !plan) {
        PyErr_SetString(PyExc_TypeError, "row(t), on a plan");
        return NULL;
    }
    double t = PyFloat_AsDouble(args[0]);
    if (PyErr_Occurred())
        return NULL;
    size_t n = read_recorded(plan);
    if (!n)
        Py_RETURN_NONE;
    return format_row(plan, t, n);
}
