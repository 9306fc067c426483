/* The ICM-20602's sampling, compiled: truth -> scale error, bias, noise, DLPF, quantisation, saturation, into
 * the data registers. icm20602.py documents the model and owns the register file, its configuration and the
 * noise generator; this file only computes, in double precision in source order (built with -ffp-contract=off,
 * see setup.py), so a seeded chip repeats to the bit. tests/test_imu_icm20602.py pins what it computes (reads
 * against the sim's truth within the noise, the same seed to the bit), tests/test_fc_core.py its input checks.
 * Why C: it runs at 2 kHz beside the FC.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

typedef struct {
    PyObject_HEAD
    double gain[6], offset[6];       /* units and scale error folded, bias */
    double k, k_accel, sigma_g, sigma_a, gyro_lsb, accel_lsb;
    long accel_every, accel_phase;
    int gyro_reg, accel_reg, int_status_reg;
    double filtered[6];
    int primed;
    Py_buffer noise;                 /* float64, C-contiguous, rows of 6 */
    Py_ssize_t noise_rows, noise_next;
} Sampler;

static void Sampler_dealloc(Sampler *self) {
    if (self->noise.obj != NULL) PyBuffer_Release(&self->noise);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int read6(PyObject *seq, double out[6], const char *name) {
    PyObject *fast = PySequence_Fast(seq, name);
    if (fast == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != 6) {
        PyErr_Format(PyExc_ValueError, "%s: expected 6 numbers", name);
        Py_DECREF(fast);
        return -1;
    }
    for (int i = 0; i < 6; i++) out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
    Py_DECREF(fast);
    return PyErr_Occurred() ? -1 : 0;
}

static int Sampler_init(Sampler *self, PyObject *args, PyObject *kw) {
    PyObject *gain, *offset;
    if (!PyArg_ParseTuple(args, "OOiii", &gain, &offset, &self->gyro_reg, &self->accel_reg, &self->int_status_reg))
        return -1;
    if (read6(gain, self->gain, "gain") < 0 || read6(offset, self->offset, "offset") < 0) return -1;
    if (self->gyro_reg < 0 || self->gyro_reg > 122 || self->accel_reg < 0 || self->accel_reg > 122 ||
        self->int_status_reg < 0 || self->int_status_reg > 127) {
        PyErr_SetString(PyExc_ValueError, "register address out of the 128-byte register file");
        return -1;
    }
    return 0;
}

/* Sampling constants from the configuration registers; the accelerometer's next sample is due at once. */
static PyObject *Sampler_configure(Sampler *self, PyObject *args) {
    if (!PyArg_ParseTuple(args, "ddddddl", &self->k, &self->k_accel, &self->sigma_g, &self->sigma_a,
                          &self->gyro_lsb, &self->accel_lsb, &self->accel_every))
        return NULL;
    if (self->accel_every < 1) {
        PyErr_SetString(PyExc_ValueError, "accel_every must be at least 1");
        return NULL;
    }
    self->accel_phase = self->accel_every - 1;
    Py_RETURN_NONE;
}

/* Empty the filters: the next sample starts them settled on its truth. */
static PyObject *Sampler_clear(Sampler *self, PyObject *unused) {
    for (int i = 0; i < 6; i++) self->filtered[i] = 0.0;
    self->primed = 0;
    Py_RETURN_NONE;
}

static PyObject *Sampler_set_noise(Sampler *self, PyObject *block) {
    Py_buffer view;
    if (PyObject_GetBuffer(block, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (view.itemsize != 8 || view.format == NULL || strcmp(view.format, "d") != 0 || view.len % 48 != 0) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_ValueError, "noise must be a C-contiguous float64 array of rows of 6");
        return NULL;
    }
    if (self->noise.obj != NULL) PyBuffer_Release(&self->noise);
    self->noise = view;
    self->noise_rows = view.len / 48;
    self->noise_next = 0;
    Py_RETURN_NONE;
}

/* The ADC's output for a reading of `counts`: rounded half to even, saturating at full scale (NaN: -32768). */
static void put_adc(char *regs, int reg, double counts) {
    if (!(-32768.0 <= counts && counts <= 32767.0)) counts = counts > 0 ? 32767.0 : -32768.0;
    int v = (int)nearbyint(counts);
    regs[reg] = (char)((v >> 8) & 0xFF);
    regs[reg + 1] = (char)(v & 0xFF);
}

/* sample(regs, gx, gy, gz, ax, ay, az): one sample into the bytearray `regs`. False, and nothing done, when
 * the noise block is used up: set_noise a new one and call again. */
static PyObject *Sampler_sample(Sampler *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 7 || !PyByteArray_Check(args[0]) || PyByteArray_GET_SIZE(args[0]) < 128) {
        PyErr_SetString(PyExc_TypeError, "sample(regs: bytearray(128), gx, gy, gz, ax, ay, az)");
        return NULL;
    }
    if (self->noise_next >= self->noise_rows) Py_RETURN_FALSE;
    double t[6];
    for (int i = 0; i < 6; i++) {
        t[i] = PyFloat_AsDouble(args[1 + i]);
        if (t[i] == -1.0 && PyErr_Occurred()) return NULL;
    }
    const double *n = (const double *)self->noise.buf + 6 * self->noise_next++;
    const double *c = self->gain, *o = self->offset;
    double *f = self->filtered;
    if (!self->primed) { /* the chip's filters start settled on the first sample after power-up */
        for (int i = 0; i < 6; i++) f[i] = t[i] * c[i] + o[i];
        self->primed = 1;
    }
    char *regs = PyByteArray_AS_STRING(args[0]);
    for (int i = 0; i < 3; i++) {
        f[i] += self->k * (t[i] * c[i] + o[i] + self->sigma_g * n[i] - f[i]);
        put_adc(regs, self->gyro_reg + 2 * i, f[i] * self->gyro_lsb);
    }
    if (++self->accel_phase >= self->accel_every) { /* the accelerometer has its own, slower output rate */
        self->accel_phase = 0;
        for (int i = 3; i < 6; i++) {
            f[i] += self->k_accel * (t[i] * c[i] + o[i] + self->sigma_a * n[i] - f[i]);
            put_adc(regs, self->accel_reg + 2 * (i - 3), f[i] * self->accel_lsb);
        }
    }
    regs[self->int_status_reg] |= 0x01; /* DATA_RDY_INT */
    Py_RETURN_TRUE;
}

static PyMethodDef Sampler_methods[] = {
    {"configure", (PyCFunction)Sampler_configure, METH_VARARGS,
     "configure(k, k_accel, sigma_g, sigma_a, gyro_lsb, accel_lsb, accel_every)"},
    {"clear", (PyCFunction)Sampler_clear, METH_NOARGS, "empty the filters"},
    {"set_noise", (PyCFunction)Sampler_set_noise, METH_O, "set_noise(block): standard normal rows of 6"},
    {"sample", (PyCFunction)(void (*)(void))Sampler_sample, METH_FASTCALL,
     "sample(regs, gx, gy, gz, ax, ay, az) -> False when the noise block is used up"},
    {NULL},
};

static PyTypeObject SamplerType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "harness.imu._sample.Sampler",
    .tp_doc = "Sampler(gain, offset, gyro_reg, accel_reg, int_status_reg): the chip's signal path.",
    .tp_basicsize = sizeof(Sampler),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Sampler_init,
    .tp_dealloc = (destructor)Sampler_dealloc,
    .tp_methods = Sampler_methods,
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "harness.imu._sample", NULL, -1, NULL};

PyMODINIT_FUNC PyInit__sample(void) {
    if (PyType_Ready(&SamplerType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    Py_INCREF(&SamplerType);
    if (PyModule_AddObject(m, "Sampler", (PyObject *)&SamplerType) < 0) {
        Py_DECREF(&SamplerType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
