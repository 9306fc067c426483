/* The emulated FC's 2 kHz hot path, compiled: gyro and accelerometer filtering, the attitude estimate, RC
 * interpolation and setpoints, the PID controller and the mixer (Betaflight 3.5's sensors/gyro.c,
 * sensors/acceleration.c, flight/imu.c, fc/fc_rc.c, flight/pid.c and flight/mixer.c).
 *
 * Why C: this runs 2000 times per simulated second, and as Python it cost three times the JSBSim step.
 * betaflight.py owns everything else (scheduler, SPI reads, RX, arming, failsafe, MSP) and documents the
 * behaviour; this file only computes. Arithmetic is double precision in source order (built with
 * -ffp-contract=off, see setup.py), and rounding is round-half-even as Python's round(), so a seeded flight
 * repeats to the bit. tests/test_fc_flight.py pins what it computes (hover, angle step, yaw rate, failsafe,
 * the same flight twice to the bit), tests/test_fc_core.py its input checks and rates.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <structmember.h>

#define ROLL 0
#define PITCH 1
#define YAW 2
#define THROTTLE 3
#define PWM_RANGE_MIN 1000.0
#define PWM_RANGE_MAX 2000.0
#define DSHOT_MIN_THROTTLE 48
#define DSHOT_MAX_THROTTLE 2047
#define ACC_1G 2048
#define ACC_CALIBRATING_CYCLES 400
#define ACC_SETTLE_LOOPS 1000 /* let the 10 Hz filter settle for 0.5 s before averaging */

typedef struct {
    PyObject_HEAD
    /* constants, from FlightController.__init__ */
    double dt, k_gyro1, k_gyro2, gyro_scale;
    double acc_biquad[5]; /* b0 b1 b2 a1 a2 */
    double kp[3], ki[3], kd[3], kf[3];
    double level_gain, horizon_gain, iterm_windup_point_inv, k_dterm1, k_dterm2;
    double tpa_breakpoint, tpa_rate, level_limit, trim_pitch, trim_roll;
    double iterm_limit, pidsum_limit, pidsum_limit_yaw, mincheck, throttle_limit;
    double motor_output_low, motor_output_high, disarm_motor_output, small_angle_cos_z;
    int throttle_clip, airmode, dshot;
    int rc_rates[3], rc_expo[3], super_rates[3];
    /* gyro */
    double gyro_zero[3], gyro_lpf1[3], gyro_adcf[3], gyro_sum[3];
    long gyro_sum_n;
    /* accelerometer: biquad state x1 x2 y1 y2 per axis */
    double acc_state[3][4];
    long long acc_adc[3], acc_zero[3], acc_cal[3], acc_sum[3];
    long acc_cal_n, acc_sum_n;
    int acc_calibrating;
    /* attitude */
    double q[4], r[3][3];
    long long attitude[3];
    char small_angle;
    /* RC and setpoints */
    double rc_command[4], rc_target[4], rc_step[4], rc_deflection[3], setpoint_rate[3];
    long interp_steps;
    /* PID and mixer */
    double pid_i[3], pid_sum[3], dterm_lpf1[3], dterm_prev[3], prev_setpoint[3];
    double motor_mix_range, motor[4];
    char armed, angle_mode, horizon_mode;
} Core;

/* Python's round(x) for a float that is to become an int: half to even, and NaN or inf is an error. */
static int round_int(double x, long long *out) {
    if (!isfinite(x)) {
        PyErr_SetString(PyExc_ValueError, "cannot convert a non-finite float to an integer");
        return -1;
    }
    *out = (long long)nearbyint(x);
    return 0;
}

static long long floordiv(long long a, long long b) {
    long long q = a / b;
    return (a % b != 0 && ((a < 0) != (b < 0))) ? q - 1 : q;
}

/* Read `n` numbers from a Python sequence. */
static int read_doubles(PyObject *seq, double *out, Py_ssize_t n, const char *name) {
    PyObject *fast = PySequence_Fast(seq, name);
    if (fast == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd numbers", name, n);
        Py_DECREF(fast);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static int read_ints(PyObject *seq, long long *out, Py_ssize_t n, const char *name) {
    double tmp[8];
    if (read_doubles(seq, tmp, n, name) < 0) return -1;
    for (Py_ssize_t i = 0; i < n; i++) out[i] = (long long)tmp[i];
    return 0;
}

static PyObject *list_of_doubles(const double *v, Py_ssize_t n) {
    PyObject *list = PyList_New(n);
    if (list == NULL) return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PyFloat_FromDouble(v[i]);
        if (item == NULL) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, i, item);
    }
    return list;
}

static PyObject *list_of_ints(const long long *v, Py_ssize_t n) {
    PyObject *list = PyList_New(n);
    if (list == NULL) return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PyLong_FromLongLong(v[i]);
        if (item == NULL) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, i, item);
    }
    return list;
}

/* -- construction ------------------------------------------------------------------------------------- */

static int get_number(PyObject *kw, const char *name, double *out) {
    PyObject *v = PyDict_GetItemString(kw, name);
    if (v == NULL) {
        PyErr_Format(PyExc_TypeError, "Core: missing constant %s", name);
        return -1;
    }
    *out = PyFloat_AsDouble(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static int get_seq(PyObject *kw, const char *name, double *out, Py_ssize_t n) {
    PyObject *v = PyDict_GetItemString(kw, name);
    if (v == NULL) {
        PyErr_Format(PyExc_TypeError, "Core: missing constant %s", name);
        return -1;
    }
    return read_doubles(v, out, n, name);
}

static int Core_init(Core *self, PyObject *args, PyObject *kw) {
    if (PyTuple_GET_SIZE(args) != 0 || kw == NULL) {
        PyErr_SetString(PyExc_TypeError, "Core takes its constants as keyword arguments");
        return -1;
    }
    struct {
        const char *name;
        double *out;
    } numbers[] = {
        {"dt", &self->dt},
        {"k_gyro1", &self->k_gyro1},
        {"k_gyro2", &self->k_gyro2},
        {"gyro_scale", &self->gyro_scale},
        {"level_gain", &self->level_gain},
        {"horizon_gain", &self->horizon_gain},
        {"iterm_windup_point_inv", &self->iterm_windup_point_inv},
        {"k_dterm1", &self->k_dterm1},
        {"k_dterm2", &self->k_dterm2},
        {"tpa_breakpoint", &self->tpa_breakpoint},
        {"tpa_rate", &self->tpa_rate},
        {"level_limit", &self->level_limit},
        {"trim_pitch", &self->trim_pitch},
        {"trim_roll", &self->trim_roll},
        {"iterm_limit", &self->iterm_limit},
        {"pidsum_limit", &self->pidsum_limit},
        {"pidsum_limit_yaw", &self->pidsum_limit_yaw},
        {"mincheck", &self->mincheck},
        {"throttle_limit", &self->throttle_limit},
        {"motor_output_low", &self->motor_output_low},
        {"motor_output_high", &self->motor_output_high},
        {"disarm_motor_output", &self->disarm_motor_output},
        {"small_angle_cos_z", &self->small_angle_cos_z},
    };
    static const char *sequences[] = {"acc_biquad", "kp", "ki", "kd", "kf", "flags", "rates", "acc_zero"};
    const size_t n_numbers = sizeof numbers / sizeof numbers[0], n_sequences = sizeof sequences / sizeof sequences[0];
    /* A misspelt constant would otherwise leave its field at zero without a word. */
    PyObject *key, *value;
    Py_ssize_t pos = 0;
    while (PyDict_Next(kw, &pos, &key, &value)) {
        const char *name = PyUnicode_AsUTF8(key);
        if (name == NULL) return -1;
        int known = 0;
        for (size_t i = 0; i < n_numbers && !known; i++) known = strcmp(name, numbers[i].name) == 0;
        for (size_t i = 0; i < n_sequences && !known; i++) known = strcmp(name, sequences[i]) == 0;
        if (!known) {
            PyErr_Format(PyExc_TypeError, "Core: unknown constant %s", name);
            return -1;
        }
    }
    for (size_t i = 0; i < n_numbers; i++)
        if (get_number(kw, numbers[i].name, numbers[i].out) < 0) return -1;
    double flags[3], rates[9];
    if (get_seq(kw, "acc_biquad", self->acc_biquad, 5) < 0 || get_seq(kw, "kp", self->kp, 3) < 0 ||
        get_seq(kw, "ki", self->ki, 3) < 0 || get_seq(kw, "kd", self->kd, 3) < 0 ||
        get_seq(kw, "kf", self->kf, 3) < 0 || get_seq(kw, "flags", flags, 3) < 0 ||
        get_seq(kw, "rates", rates, 9) < 0)
        return -1;
    self->throttle_clip = flags[0] != 0.0;
    self->airmode = flags[1] != 0.0;
    self->dshot = flags[2] != 0.0;
    for (int i = 0; i < 3; i++) {
        self->rc_rates[i] = (int)rates[i];
        self->rc_expo[i] = (int)rates[3 + i];
        self->super_rates[i] = (int)rates[6 + i];
    }
    PyObject *acc_zero = PyDict_GetItemString(kw, "acc_zero");
    self->acc_calibrating = acc_zero == NULL || acc_zero == Py_None;
    if (!self->acc_calibrating && read_ints(acc_zero, self->acc_zero, 3, "acc_zero") < 0) return -1;
    self->q[0] = 1.0;
    self->r[0][0] = self->r[1][1] = self->r[2][2] = 1.0;
    self->small_angle = 1;
    self->rc_command[THROTTLE] = self->rc_target[THROTTLE] = PWM_RANGE_MIN;
    for (int i = 0; i < 4; i++) self->motor[i] = self->disarm_motor_output;
    return 0;
}

/* -- sensors ------------------------------------------------------------------------------------------ */

/* The three big-endian int16 after the address byte of an SPI burst read (the list xfer2 returned). */
static int burst3(PyObject *rx, long raw[3]) {
    if (!PyList_Check(rx) || PyList_GET_SIZE(rx) < 7) {
        PyErr_SetString(PyExc_ValueError, "expected the 7-byte list of an SPI burst read");
        return -1;
    }
    for (int i = 0; i < 3; i++) {
        long hi = PyLong_AsLong(PyList_GET_ITEM(rx, 1 + 2 * i));
        long lo = PyLong_AsLong(PyList_GET_ITEM(rx, 2 + 2 * i));
        if ((hi == -1 || lo == -1) && PyErr_Occurred()) return -1;
        long v = ((hi & 0xFF) << 8) | (lo & 0xFF);
        raw[i] = v >= 0x8000 ? v - 0x10000 : v;
    }
    return 0;
}

/* Gyro: calibrated zero removed, PT1 100 Hz then PT1 300 Hz, summed for the attitude task. */
static PyObject *Core_gyro(Core *self, PyObject *rx) {
    long raw[3];
    if (burst3(rx, raw) < 0) return NULL;
    for (int i = 0; i < 3; i++) {
        self->gyro_lpf1[i] += self->k_gyro1 * ((raw[i] - self->gyro_zero[i]) * self->gyro_scale - self->gyro_lpf1[i]);
        self->gyro_adcf[i] += self->k_gyro2 * (self->gyro_lpf1[i] - self->gyro_adcf[i]);
        self->gyro_sum[i] += self->gyro_adcf[i];
    }
    self->gyro_sum_n += 1;
    Py_RETURN_NONE;
}

/* accUpdate: 10 Hz biquad, calibration (the first 400 samples after settling), zero offset, accumulate. */
static PyObject *Core_acc(Core *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "acc(rx, loop)");
        return NULL;
    }
    long raw[3];
    if (burst3(args[0], raw) < 0) return NULL;
    long loop = PyLong_AsLong(args[1]);
    if (loop == -1 && PyErr_Occurred()) return NULL;
    const double *b = self->acc_biquad;
    for (int i = 0; i < 3; i++) {
        double *s = self->acc_state[i]; /* x1 x2 y1 y2 */
        double x = (double)raw[i];
        double y = b[0] * x + b[1] * s[0] + b[2] * s[1] - b[3] * s[2] - b[4] * s[3];
        s[1] = s[0];
        s[0] = x;
        s[3] = s[2];
        s[2] = y;
        if (round_int(y, &self->acc_adc[i]) < 0) return NULL;
    }
    if (self->acc_calibrating) {
        if (loop >= ACC_SETTLE_LOOPS) {
            for (int i = 0; i < 3; i++) self->acc_cal[i] += self->acc_adc[i];
            if (++self->acc_cal_n == ACC_CALIBRATING_CYCLES) {
                for (int i = 0; i < 3; i++) self->acc_zero[i] = floordiv(self->acc_cal[i] + 200, 400);
                self->acc_zero[2] -= ACC_1G;
                self->acc_calibrating = 0;
            }
        }
        Py_RETURN_NONE;
    }
    for (int i = 0; i < 3; i++) {
        self->acc_adc[i] -= self->acc_zero[i];
        self->acc_sum[i] += self->acc_adc[i];
    }
    self->acc_sum_n += 1;
    Py_RETURN_NONE;
}

/* imuCalculateEstimatedAttitude: Mahony filter on the averaged gyro and accelerometer. */
static PyObject *Core_attitude_update(Core *self, PyObject *time_us_obj) {
    long long time_us = PyLong_AsLongLong(time_us_obj);
    if (time_us == -1 && PyErr_Occurred()) return NULL;
    if (self->gyro_sum_n == 0) Py_RETURN_NONE;
    const double d2r = M_PI / 180.0;
    double n_g = (double)self->gyro_sum_n;
    double gx = self->gyro_sum[0] / n_g * d2r, gy = self->gyro_sum[1] / n_g * d2r, gz = self->gyro_sum[2] / n_g * d2r;
    double dt = n_g * self->dt;
    self->gyro_sum[0] = self->gyro_sum[1] = self->gyro_sum[2] = 0.0;
    self->gyro_sum_n = 0;
    int use_acc = 0;
    double ax = 0.0, ay = 0.0, az = 0.0;
    if (self->acc_sum_n) {
        double n_a = (double)self->acc_sum_n;
        ax = (double)self->acc_sum[0] / n_a;
        ay = (double)self->acc_sum[1] / n_a;
        az = (double)self->acc_sum[2] / n_a;
        self->acc_sum[0] = self->acc_sum[1] = self->acc_sum[2] = 0;
        self->acc_sum_n = 0;
        double mag = (ax * ax + ay * ay + az * az) * 100 / (double)(ACC_1G * ACC_1G);
        use_acc = 81 < mag && mag < 121; /* accept 0.9 g .. 1.1 g only */
    }
    /* imuUseFastGains: 10x the gain while disarmed in the first 20 s, to converge after boot. */
    double kp = 0.25 * ((!self->armed && time_us < 20000000) ? 10.0 : 1.0);
    double (*r)[3] = self->r;
    if (use_acc) {
        double norm = 1.0 / sqrt(ax * ax + ay * ay + az * az);
        ax = ax * norm;
        ay = ay * norm;
        az = az * norm;
        double ex = ay * r[2][2] - az * r[2][1];
        double ey = az * r[2][0] - ax * r[2][2];
        double ez = ax * r[2][1] - ay * r[2][0];
        gx += kp * ex;
        gy += kp * ey;
        gz += kp * ez;
    }
    gx *= 0.5 * dt;
    gy *= 0.5 * dt;
    gz *= 0.5 * dt;
    double w = self->q[0], x = self->q[1], y = self->q[2], z = self->q[3];
    double w1 = w - x * gx - y * gy - z * gz;
    double x1 = x + w * gx + y * gz - z * gy;
    double y1 = y + w * gy - x * gz + z * gx;
    double z1 = z + w * gz + x * gy - y * gx;
    double n = 1.0 / sqrt(w1 * w1 + x1 * x1 + y1 * y1 + z1 * z1);
    w = w1 * n;
    x = x1 * n;
    y = y1 * n;
    z = z1 * n;
    self->q[0] = w;
    self->q[1] = x;
    self->q[2] = y;
    self->q[3] = z;
    double xx = x * x, yy = y * y, zz = z * z;
    double xy = x * y, xz = x * z, yz = y * z, wx = w * x, wy = w * y, wz = w * z;
    r[0][0] = 1 - 2 * yy - 2 * zz;
    r[0][1] = 2 * (xy - wz);
    r[0][2] = 2 * (xz + wy);
    r[1][0] = 2 * (xy + wz);
    r[1][1] = 1 - 2 * xx - 2 * zz;
    r[1][2] = 2 * (yz - wx);
    r[2][0] = 2 * (xz - wy);
    r[2][1] = 2 * (yz + wx);
    r[2][2] = 1 - 2 * xx - 2 * yy;
    const double k = 1800.0 / M_PI;
    long long roll, pitch, yaw;
    double sin_pitch = -r[2][0];
    sin_pitch = sin_pitch < 1.0 ? sin_pitch : 1.0;
    sin_pitch = sin_pitch > -1.0 ? sin_pitch : -1.0;
    if (round_int(-atan2(r[1][0], r[0][0]) * k, &yaw) < 0 || round_int(atan2(r[2][1], r[2][2]) * k, &roll) < 0 ||
        round_int((0.5 * M_PI - acos(sin_pitch)) * k, &pitch) < 0)
        return NULL;
    self->attitude[0] = roll;
    self->attitude[1] = pitch;
    self->attitude[2] = yaw < 0 ? yaw + 3600 : yaw;
    self->small_angle = r[2][2] > self->small_angle_cos_z;
    Py_RETURN_NONE;
}

/* -- RC: setpoints and interpolation ------------------------------------------------------------------ */

/* calculateSetpointRate for one axis: stick deflection in [-1, 1] -> deg/s. */
static double betaflight_rate(double x, int rc_rate, int rc_expo, int super_rate) {
    double ax = fabs(x);
    if (rc_expo) {
        double e = rc_expo / 100.0;
        x = x * ax * ax * ax * e + x * (1.0 - e);
    }
    double rate = rc_rate / 100.0;
    if (rate > 2.0) rate += 14.54 * (rate - 2.0);
    double angle_rate = 200.0 * rate * x;
    if (super_rate) {
        double factor = 1.0 - ax * super_rate / 100.0;
        factor = factor < 0.01 ? 0.01 : factor;
        angle_rate *= 1.0 / (factor > 1.0 ? 1.0 : factor);
    }
    angle_rate = angle_rate < -1998.0 ? -1998.0 : angle_rate;
    return angle_rate > 1998.0 ? 1998.0 : angle_rate;
}

static PyObject *apply_betaflight_rates(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "apply_betaflight_rates(rc_command_f, rc_rate, rc_expo, super_rate)");
        return NULL;
    }
    double x = PyFloat_AsDouble(args[0]);
    long rc_rate = PyLong_AsLong(args[1]), rc_expo = PyLong_AsLong(args[2]), super_rate = PyLong_AsLong(args[3]);
    if (PyErr_Occurred()) return NULL;
    return PyFloat_FromDouble(betaflight_rate(x, (int)rc_rate, (int)rc_expo, (int)super_rate));
}

static void update_setpoints(Core *self) {
    for (int axis = 0; axis < 3; axis++) {
        double d = self->rc_command[axis] / 500.0;
        self->rc_deflection[axis] = d;
        if (axis == YAW || !self->angle_mode) /* angle mode uses only the deflection on roll and pitch */
            self->setpoint_rate[axis] =
                betaflight_rate(d, self->rc_rates[axis], self->rc_expo[axis], self->super_rates[axis]);
    }
}

/* A new rcCommand target from updateRcCommands: interpolate towards it over `steps` PID loops. */
static PyObject *Core_rc_target(Core *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "rc_target(target, steps)");
        return NULL;
    }
    if (read_doubles(args[0], self->rc_target, 4, "target") < 0) return NULL;
    long steps = PyLong_AsLong(args[1]);
    if (steps == -1 && PyErr_Occurred()) return NULL;
    int same = 1;
    for (int i = 0; i < 4; i++) same = same && self->rc_target[i] == self->rc_command[i];
    if (same) {
        self->interp_steps = 0;
    } else if (steps > 1) {
        self->interp_steps = steps;
        for (int i = 0; i < 4; i++) self->rc_step[i] = (self->rc_target[i] - self->rc_command[i]) / steps;
    } else {
        for (int i = 0; i < 4; i++) self->rc_command[i] = self->rc_target[i];
        self->interp_steps = 0;
        update_setpoints(self);
    }
    Py_RETURN_NONE;
}

/* -- PID and mixer ------------------------------------------------------------------------------------ */

static double motor_command(const Core *self, double value) {
    if (self->dshot) {
        long v = (long)value; /* DShot carries an integer */
        return v < DSHOT_MIN_THROTTLE
                   ? 0.0
                   : (double)(v - DSHOT_MIN_THROTTLE) / (double)(DSHOT_MAX_THROTTLE - DSHOT_MIN_THROTTLE);
    }
    double x = (value - PWM_RANGE_MIN) / (PWM_RANGE_MAX - PWM_RANGE_MIN);
    x = 0.0 > x ? 0.0 : x;
    return 1.0 < x ? 1.0 : x;
}

static inline double clamp(double x, double lo, double hi) {
    x = lo > x ? lo : x; /* spelt as Python's max(x, lo), then min(., hi): NaN and ties come out the same */
    return hi < x ? hi : x;
}

/* One PID loop's tail: one RC interpolation step, then pidController and mixTable. Returns M1..M4 in [0, 1]. */
static PyObject *Core_pid_and_mix(Core *self, PyObject *unused) {
    if (self->interp_steps > 0) {
        self->interp_steps -= 1;
        for (int i = 0; i < 4; i++) self->rc_command[i] += self->rc_step[i];
        if (self->interp_steps == 0)
            for (int i = 0; i < 4; i++) self->rc_command[i] = self->rc_target[i];
        update_setpoints(self);
    }
    const double dt = self->dt;
    const double throttle_cmd = self->rc_command[THROTTLE];
    double tpa = 1.0;
    if (throttle_cmd > self->tpa_breakpoint) {
        double span = PWM_RANGE_MAX - self->tpa_breakpoint;
        double over = throttle_cmd - self->tpa_breakpoint;
        tpa = 1.0 - (span < over ? span : over) / span * (self->tpa_rate / 100.0);
    }
    double dyn_ci = (1.0 - self->motor_mix_range) * self->iterm_windup_point_inv;
    dyn_ci = dyn_ci > 1.0 ? dt : dyn_ci * dt;
    int saturated = self->motor_mix_range >= 1.0;
    int level = self->angle_mode || self->horizon_mode;
    double setpoints[3];
    if (level) {
        /* pidLevel: angle from the stick, error against the estimated attitude, times the level gain. */
        double limit = self->level_limit, gain, base_roll, base_pitch;
        if (self->angle_mode) {
            gain = self->level_gain;
            base_roll = base_pitch = 0.0;
        } else {
            gain = self->horizon_gain;
            base_roll = self->setpoint_rate[ROLL];
            base_pitch = self->setpoint_rate[PITCH];
        }
        double a = clamp(limit * self->rc_deflection[ROLL], -limit, limit);
        double b = clamp(limit * self->rc_deflection[PITCH], -limit, limit);
        setpoints[ROLL] = base_roll + (a - (double)(self->attitude[ROLL] - (long long)self->trim_roll) / 10.0) * gain;
        setpoints[PITCH] =
            base_pitch + (b - (double)(self->attitude[PITCH] - (long long)self->trim_pitch) / 10.0) * gain;
        setpoints[YAW] = self->setpoint_rate[YAW];
    } else {
        for (int i = 0; i < 3; i++) setpoints[i] = self->setpoint_rate[i];
    }
    const double iterm_limit = self->iterm_limit;
    for (int axis = 0; axis < 3; axis++) {
        double setpoint = setpoints[axis];
        double gyro = self->gyro_adcf[axis];
        double error = setpoint - gyro;
        double i_old = self->pid_i[axis];
        double i_new = i_old + self->ki[axis] * error * dyn_ci;
        if (i_new > iterm_limit)
            i_new = iterm_limit;
        else if (i_new < -iterm_limit)
            i_new = -iterm_limit;
        if (!saturated || fabs(i_new) < fabs(i_old)) self->pid_i[axis] = i_old = i_new;
        /* D on measurement, through the D-term PT1s (100 Hz, then 200 Hz). */
        self->dterm_lpf1[axis] += self->k_dterm1 * (gyro - self->dterm_lpf1[axis]);
        double p_old = self->dterm_prev[axis];
        double dterm = p_old + self->k_dterm2 * (self->dterm_lpf1[axis] - p_old);
        self->dterm_prev[axis] = dterm;
        double total = (self->kp[axis] * error - self->kd[axis] * (dterm - p_old) / dt) * tpa + i_old;
        if (!level) /* feedforward is off in every self-levelling mode */
            total += self->kf[axis] * (setpoint - self->prev_setpoint[axis]) / dt;
        self->prev_setpoint[axis] = setpoint;
        self->pid_sum[axis] = total;
    }
    double lim = self->pidsum_limit, lim_yaw = self->pidsum_limit_yaw;
    double roll = clamp(self->pid_sum[ROLL], -lim, lim) / 1000.0;
    double pitch = clamp(self->pid_sum[PITCH], -lim, lim) / 1000.0;
    double yaw = -clamp(self->pid_sum[YAW], -lim_yaw, lim_yaw) / 1000.0; /* yaw_motors_reversed off: props in */
    double throttle = (throttle_cmd - self->mincheck) / (PWM_RANGE_MAX - self->mincheck);
    throttle = throttle < 0.0 ? 0.0 : throttle > 1.0 ? 1.0 : throttle;
    if (self->throttle_clip)
        throttle = self->throttle_limit < throttle ? self->throttle_limit : throttle;
    else
        throttle *= self->throttle_limit;
    /* QUAD X rows of MIXER_QUADX (betaflight.py), written out. */
    double m[4] = {-roll + pitch - yaw, -roll - pitch + yaw, roll + pitch + yaw, roll - pitch - yaw};
    double mix_max = m[0], mix_min = m[0];
    for (int i = 1; i < 4; i++) {
        mix_max = m[i] > mix_max ? m[i] : mix_max;
        mix_min = m[i] < mix_min ? m[i] : mix_min;
    }
    double mix_range = mix_max - mix_min;
    self->motor_mix_range = mix_range;
    if (mix_range > 1.0) {
        for (int i = 0; i < 4; i++) m[i] = m[i] / mix_range;
        if (self->airmode) throttle = 0.5;
    } else if (self->airmode || throttle > 0.5) {
        throttle = -mix_min > throttle ? -mix_min : throttle;
        throttle = 1.0 - mix_max < throttle ? 1.0 - mix_max : throttle;
    }
    if (!self->armed) {
        for (int i = 0; i < 4; i++) self->motor[i] = self->disarm_motor_output;
        return Py_BuildValue("(dddd)", 0.0, 0.0, 0.0, 0.0);
    }
    double low = self->motor_output_low, high = self->motor_output_high, out_range = high - low;
    for (int i = 0; i < 4; i++) self->motor[i] = clamp(low + out_range * (m[i] + throttle), low, high);
    return Py_BuildValue("(dddd)", motor_command(self, self->motor[0]), motor_command(self, self->motor[1]),
                         motor_command(self, self->motor[2]), motor_command(self, self->motor[3]));
}

/* -- attributes --------------------------------------------------------------------------------------- */

#define LIST_GETTER(name, field, n, kind)                                \
    static PyObject *Core_get_##name(Core *self, void *closure) {        \
        return list_of_##kind(self->field, n);                           \
    }
LIST_GETTER(gyro_adcf, gyro_adcf, 3, doubles)
LIST_GETTER(gyro_zero, gyro_zero, 3, doubles)
LIST_GETTER(acc_adc, acc_adc, 3, ints)
LIST_GETTER(acc_zero, acc_zero, 3, ints)
LIST_GETTER(q, q, 4, doubles)
LIST_GETTER(attitude, attitude, 3, ints)
LIST_GETTER(rc_command, rc_command, 4, doubles)
LIST_GETTER(rc_deflection, rc_deflection, 3, doubles)
LIST_GETTER(setpoint_rate, setpoint_rate, 3, doubles)
LIST_GETTER(pid_i, pid_i, 3, doubles)
LIST_GETTER(pid_sum, pid_sum, 3, doubles)
LIST_GETTER(motor, motor, 4, doubles)

static int refuse_delete(PyObject *v, const char *name) {
    if (v != NULL) return 0;
    PyErr_Format(PyExc_AttributeError, "cannot delete %s", name);
    return -1;
}

static int Core_set_gyro_zero(Core *self, PyObject *v, void *closure) {
    return refuse_delete(v, "gyro_zero") < 0 ? -1 : read_doubles(v, self->gyro_zero, 3, "gyro_zero");
}

static int Core_set_pid_i(Core *self, PyObject *v, void *closure) {
    return refuse_delete(v, "pid_i") < 0 ? -1 : read_doubles(v, self->pid_i, 3, "pid_i");
}

static PyObject *Core_get_r_mat(Core *self, void *closure) {
    return Py_BuildValue("[[ddd][ddd][ddd]]", self->r[0][0], self->r[0][1], self->r[0][2], self->r[1][0],
                         self->r[1][1], self->r[1][2], self->r[2][0], self->r[2][1], self->r[2][2]);
}

static PyObject *Core_get_small_angle(Core *self, void *closure) { return PyBool_FromLong(self->small_angle); }

static PyObject *Core_get_acc_calibrating(Core *self, void *closure) {
    return PyBool_FromLong(self->acc_calibrating);
}

static PyGetSetDef Core_getset[] = {
    {"gyro_adcf", (getter)Core_get_gyro_adcf, NULL, "filtered gyro, deg/s", NULL},
    {"gyro_zero", (getter)Core_get_gyro_zero, (setter)Core_set_gyro_zero, "gyro calibration, counts", NULL},
    {"acc_adc", (getter)Core_get_acc_adc, NULL, "filtered accelerometer less its zero, counts", NULL},
    {"acc_zero", (getter)Core_get_acc_zero, NULL, "accelerometer calibration, counts", NULL},
    {"acc_calibrating", (getter)Core_get_acc_calibrating, NULL, "the accelerometer is still calibrating", NULL},
    {"q", (getter)Core_get_q, NULL, "attitude quaternion w x y z, body -> earth", NULL},
    {"r_mat", (getter)Core_get_r_mat, NULL, "attitude rotation matrix", NULL},
    {"attitude", (getter)Core_get_attitude, NULL, "roll, pitch (decideg), yaw (decideg 0..3599)", NULL},
    {"small_angle", (getter)Core_get_small_angle, NULL, "tilt within small_angle", NULL},
    {"rc_command", (getter)Core_get_rc_command, NULL, "rcCommand R P Y T", NULL},
    {"rc_deflection", (getter)Core_get_rc_deflection, NULL, "stick deflection R P Y in [-1, 1]", NULL},
    {"setpoint_rate", (getter)Core_get_setpoint_rate, NULL, "rate setpoints, deg/s", NULL},
    {"pid_i", (getter)Core_get_pid_i, (setter)Core_set_pid_i, "I terms", NULL},
    {"pid_sum", (getter)Core_get_pid_sum, NULL, "PID sums", NULL},
    {"motor", (getter)Core_get_motor, NULL, "motor outputs (DShot value or PWM us)", NULL},
    {NULL},
};

static PyMemberDef Core_members[] = {
    {"armed", T_BOOL, offsetof(Core, armed), 0, "motors run"},
    {"angle_mode", T_BOOL, offsetof(Core, angle_mode), 0, "ANGLE flight mode"},
    {"horizon_mode", T_BOOL, offsetof(Core, horizon_mode), 0, "HORIZON flight mode"},
    {"motor_mix_range", T_DOUBLE, offsetof(Core, motor_mix_range), READONLY, "the last mix's range"},
    {NULL},
};

static PyMethodDef Core_methods[] = {
    {"gyro", (PyCFunction)Core_gyro, METH_O, "gyro(rx): filter one gyro burst read"},
    {"acc", (PyCFunction)(void (*)(void))Core_acc, METH_FASTCALL, "acc(rx, loop): one accelerometer burst read"},
    {"attitude_update", (PyCFunction)Core_attitude_update, METH_O, "attitude_update(time_us)"},
    {"rc_target", (PyCFunction)(void (*)(void))Core_rc_target, METH_FASTCALL, "rc_target(target, steps)"},
    {"pid_and_mix", (PyCFunction)Core_pid_and_mix, METH_NOARGS, "RC interpolation, PID, mixer: M1..M4"},
    {NULL},
};

static PyTypeObject CoreType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "harness.fc._loop.Core",
    .tp_doc = "The FC's 2 kHz hot path: sensors, attitude, RC setpoints, PID and mixer.",
    .tp_basicsize = sizeof(Core),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Core_init,
    .tp_methods = Core_methods,
    .tp_members = Core_members,
    .tp_getset = Core_getset,
};

static PyMethodDef module_methods[] = {
    {"apply_betaflight_rates", (PyCFunction)(void (*)(void))apply_betaflight_rates, METH_FASTCALL,
     "calculateSetpointRate for one axis: stick deflection in [-1, 1] -> deg/s."},
    {NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "harness.fc._loop", NULL, -1, module_methods};

PyMODINIT_FUNC PyInit__loop(void) {
    if (PyType_Ready(&CoreType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    Py_INCREF(&CoreType);
    if (PyModule_AddObject(m, "Core", (PyObject *)&CoreType) < 0) {
        Py_DECREF(&CoreType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
