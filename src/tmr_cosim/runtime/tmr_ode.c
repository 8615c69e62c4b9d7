/* The one ODE's evaluation in C (included by stepper.c): ode_evaluate(address, t, y, dy),
 * the loop of tmr_cosim.fmu.ode_group.ODEGroup.evaluate (its Python twin, the oracle it is
 * tested against to the bit) over a tmr_ode record (tmr_plan.h) that the group fills.
 *
 * For every member in the stepping order: the time, and its states from y; then, in the same
 * order, its inputs copied from the outputs of the members they come from and set, its outputs
 * read; then the late inputs (from members at or after it) set again; then, where dy is given,
 * the derivatives of every member with states into dy, each checked finite.  No number is
 * changed on the way (copies only), so the values are the Python loop's.  Returns None, or
 * (member index, what failed: enum tmr_ode_failure, status; for a non-finite derivative the
 * index of the state). */

static int ode_set_inputs(tmr_ode_member *m)
{
    return m->fmi3 ? m->set_f64(m->component, m->in_vrs, m->n_in, m->in_vals, m->n_in)
                   : m->set_real(m->component, m->in_vrs, m->n_in, m->in_vals);
}

static PyObject *ode_failed(size_t member, int what, long status)
{
    return Py_BuildValue("(nil)", (Py_ssize_t)member, what, status);
}

/* members[i]'s inputs and outputs (the second loop); NULL, or the failure */
static PyObject *ode_propagate(tmr_ode *ode)
{
    tmr_ode_member *ms = ode->members;
    for (size_t i = 0; i < ode->n_members; i++) {
        tmr_ode_member *m = &ms[i];
        if (m->n_in) {
            for (size_t k = 0; k < m->n_in; k++)
                m->in_vals[k] = ms[m->src_member[k]].out_vals[m->src_pos[k]];
            int rc = ode_set_inputs(m);
            if (rc > 1)
                return ode_failed(i, TMR_ODE_SET_REAL, rc);
        }
        if (m->n_out) {
            int rc = m->fmi3 ? m->get_f64(m->component, m->out_vrs, m->n_out, m->out_vals,
                                          m->n_out)
                             : m->get_real(m->component, m->out_vrs, m->n_out, m->out_vals);
            if (rc > 1)
                return ode_failed(i, TMR_ODE_GET_REAL, rc);
        }
    }
    for (size_t i = 0; i < ode->n_members; i++) {
        tmr_ode_member *m = &ms[i];
        if (!m->n_late)
            continue;
        for (size_t j = 0; j < m->n_late; j++) {
            size_t k = m->late[j];
            m->in_vals[k] = ms[m->src_member[k]].out_vals[m->src_pos[k]];
        }
        int rc = ode_set_inputs(m);
        if (rc > 1)
            return ode_failed(i, TMR_ODE_SET_REAL, rc);
    }
    return NULL;
}

static PyObject *ode_evaluate(PyObject *module, PyObject *args)
{
    (void)module;
    unsigned long long address;
    double t;
    Py_buffer y, dy = {0};
    PyObject *dy_obj;
    if (!PyArg_ParseTuple(args, "Kdy*O:ode_evaluate", &address, &t, &y, &dy_obj))
        return NULL;
    tmr_ode *ode = (tmr_ode *)(uintptr_t)address;
    PyObject *result = NULL;
    if (dy_obj != Py_None && PyObject_GetBuffer(dy_obj, &dy, PyBUF_WRITABLE) < 0)
        goto done;
    if ((size_t)y.len != ode->nx * sizeof(double) ||
        (dy.buf && (size_t)dy.len != ode->nx * sizeof(double))) {
        PyErr_SetString(PyExc_ValueError, "ode_evaluate: y and dy must hold nx doubles");
        goto done;
    }
    const double *yv = y.buf;
    for (size_t i = 0; i < ode->n_members && !result; i++) {
        tmr_ode_member *m = &ode->members[i];
        int rc = m->set_time(m->component, t);
        if (rc > 1) {
            result = ode_failed(i, TMR_ODE_SET_TIME, rc);
        } else if (m->nx) {
            memcpy(m->x, yv + m->offset, m->nx * sizeof(double));
            rc = m->set_x(m->component, m->x, m->nx);
            if (rc > 1)
                result = ode_failed(i, TMR_ODE_SET_X, rc);
        }
    }
    if (!result)
        result = ode_propagate(ode);
    for (size_t i = 0; dy.buf && !result && i < ode->n_members; i++) {
        tmr_ode_member *m = &ode->members[i];
        if (!m->nx)
            continue;
        int rc = m->get_dx(m->component, m->dx, m->nx);
        if (rc > 1) {
            result = ode_failed(i, TMR_ODE_GET_DX, rc);
            break;
        }
        for (size_t j = 0; j < m->nx && !result; j++)
            if (!isfinite(m->dx[j]))
                result = ode_failed(i, TMR_ODE_NON_FINITE, (long)j);
        memcpy((double *)dy.buf + m->offset, m->dx, m->nx * sizeof(double));
    }
    if (!result)
        result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&y);
    if (dy.buf)
        PyBuffer_Release(&dy);
    return result;
}

static PyMethodDef module_methods[] = {
    {"ode_evaluate", ode_evaluate, METH_VARARGS,
     "ode_evaluate(address, t, y, dy): the one ODE's members at (t, y), dy their derivatives "
     "(None: the outputs only); None or (member, what failed, status)"},
    {NULL, NULL, 0, NULL},
};
