/* Random FMI 2.0 call sequences against the generated ShipPlant.c, linked into one program and
   built with -fsanitize=address,undefined (tests/test_hardening.py).  Any sanitizer report
   aborts the program; the harness itself checks a few promises of the FMU:
   - a call on a freed instance (freeInstance twice, doStep after free) returns fmi2Error;
   - after doStep returns fmi2OK every Real output is finite;
   - a corrupted serialized state is either refused or yields a state that can be stepped.
   Usage: fmi2_fuzz GUID SEED CALLS */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define SLOTS 3
#define NVR 40 /* more than the FMU has: unknown value references are part of the test */

static unsigned long long rng_state;
static unsigned rnd(void)
{
    rng_state = rng_state * 6364136223846793005ULL + 1442695040888963407ULL;
    return (unsigned)(rng_state >> 33);
}
static double rnd_real(void)
{
    static const double special[] = {0.0, -0.0, 1.0, -1.0, 1e-300, 1e300, -1e300, 0.1, 100.0};
    switch (rnd() % 8) {
    case 0: return special[rnd() % (sizeof(special) / sizeof(special[0]))];
    case 1: return NAN;
    case 2: return rnd() % 2 ? INFINITY : -INFINITY;
    case 3: return (double)(int)(rnd() % 5) - 1.0;
    default: return ((double)rnd() / 2147483648.0 - 1.0) * pow(10.0, (double)(rnd() % 12) - 4.0);
    }
}

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env; (void)name; (void)status; (void)category;
    if (!message) abort();
    char buf[2048];
    va_list ap;
    va_start(ap, message);
    vsnprintf(buf, sizeof(buf), message, ap);
    va_end(ap);
}

static int failures = 0;
#define EXPECT(cond, what) do { if (!(cond)) { \
    fprintf(stderr, "harness: %s (line %d)\n", what, __LINE__); failures++; } } while (0)

int main(int argc, char **argv)
{
    if (argc != 4) return 2;
    const char *guid = argv[1];
    rng_state = strtoull(argv[2], NULL, 10) * 2654435761ULL + 1;
    long calls = strtol(argv[3], NULL, 10);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component live[SLOTS] = {0}, stale[SLOTS] = {0};
    fmi2FMUstate states[SLOTS] = {0};
    fmi2Component owner[SLOTS] = {0};
    long ok = 0, err = 0;
    for (long k = 0; k < calls; k++) {
        int s = (int)(rnd() % SLOTS);
        fmi2Component c = live[s];
        fmi2Status st = fmi2OK;
        fmi2ValueReference vr[4];
        fmi2Real r[4];
        fmi2Integer iv[4];
        fmi2Boolean bv[4];
        size_t n = rnd() % 5;
        for (size_t i = 0; i < 4; i++) {
            vr[i] = rnd() % NVR;
            r[i] = rnd_real();
            iv[i] = (fmi2Integer)(rnd() % 5) - 1;
            bv[i] = (fmi2Boolean)(rnd() % 3);
        }
        switch (rnd() % 22) {
        case 0:
            if (!c) {
                live[s] = fmi2Instantiate("fuzz", rnd() % 8 ? fmi2CoSimulation
                                          : fmi2ModelExchange, rnd() % 10 ? guid : "bad",
                                          "", &cb, fmi2False, (fmi2Boolean)(rnd() % 2));
            }
            break;
        case 1:
            if (c) {
                for (int j = 0; j < SLOTS; j++)
                    if (states[j] && owner[j] == c) {
                        fmi2FreeFMUstate(c, &states[j]);
                        owner[j] = NULL;
                    }
                fmi2FreeInstance(c);
                stale[s] = c;
                live[s] = NULL;
            }
            break;
        case 2: /* freeInstance twice, and calls after free */
            if (stale[s] && stale[s] != live[0] && stale[s] != live[1] && stale[s] != live[2]) {
                fmi2FreeInstance(stale[s]);
                EXPECT(fmi2DoStep(stale[s], 0.0, 0.1, fmi2True) == fmi2Error,
                       "doStep after free must return fmi2Error");
                EXPECT(fmi2GetReal(stale[s], vr, n, r) == fmi2Error,
                       "getReal after free must return fmi2Error");
                EXPECT(fmi2Terminate(stale[s]) == fmi2Error,
                       "terminate after free must return fmi2Error");
            }
            break;
        case 3: st = fmi2SetupExperiment(c, rnd() % 2, rnd_real(), rnd_real(), rnd() % 2,
                                         rnd_real()); break;
        case 4: st = fmi2EnterInitializationMode(c); break;
        case 5: st = fmi2ExitInitializationMode(c); break;
        case 6: st = fmi2Terminate(c); break;
        case 7: st = fmi2Reset(c); break;
        case 8: case 9: st = fmi2SetReal(c, vr, n, r); break;
        case 10: st = fmi2GetReal(c, vr, n, r); break;
        case 11: st = rnd() % 2 ? fmi2SetInteger(c, vr, n, iv) : fmi2GetInteger(c, vr, n, iv);
            break;
        case 12: st = rnd() % 2 ? fmi2SetBoolean(c, vr, n, bv) : fmi2GetBoolean(c, vr, n, bv);
            break;
        case 13: case 14: case 15: {
            double t = rnd() % 6 ? fabs(rnd_real()) : rnd_real();
            double h = rnd() % 4 ? 0.1 * (1 + rnd() % 10) : rnd_real();
            st = fmi2DoStep(c, t, h, fmi2True);
            if (st == fmi2OK) {
                fmi2ValueReference all[NVR];
                fmi2Real val[NVR];
                for (int i = 0; i < NVR; i++) all[i] = (fmi2ValueReference)i;
                /* outputs are the value references the FMU accepts as Real */
                for (int i = 0; i < NVR; i++)
                    if (fmi2GetReal(c, &all[i], 1, &val[i]) == fmi2OK)
                        { if (!isfinite(val[i])) fprintf(stderr, "vr %d = %g\n", i, val[i]); EXPECT(isfinite(val[i]), "a Real value is not finite after doStep OK"); }
            }
            break;
        }
        case 16:
            if (c) {
                if (states[s] && owner[s] != c) break;
                st = fmi2GetFMUstate(c, &states[s]);
                if (st == fmi2OK) owner[s] = c;
            }
            break;
        case 17:
            if (c && states[s] && owner[s] == c) st = fmi2SetFMUstate(c, states[s]);
            break;
        case 18:
            if (c && states[s] && owner[s] == c) {
                st = fmi2FreeFMUstate(c, &states[s]);
                owner[s] = NULL;
            }
            break;
        case 19: case 20:
            if (c && states[s] && owner[s] == c) {
                size_t size = 0;
                if (fmi2SerializedFMUstateSize(c, states[s], &size) != fmi2OK) break;
                fmi2Byte *buf = (fmi2Byte *)malloc(size + 8);
                if (fmi2SerializeFMUstate(c, states[s], buf, size) == fmi2OK) {
                    int flips = (int)(rnd() % 4);
                    for (int f = 0; f < flips; f++) buf[rnd() % size] = (fmi2Byte)rnd();
                    if (rnd() % 4 == 0) {
                        int mode = (int)rnd();
                        /* the mode field: after the GUID and the magic number */
                        size_t at = strlen(guid) + 1 + sizeof(unsigned);
                        if (at + sizeof(int) <= size) memcpy(buf + at, &mode, sizeof(int));
                    }
                    size_t use = rnd() % 8 ? size : size + (rnd() % 16) - 8;
                    fmi2FMUstate fresh = NULL;
                    st = fmi2DeSerializeFMUstate(c, buf, use, &fresh);
                    if (st == fmi2OK) {
                        fmi2SetFMUstate(c, fresh);
                        fmi2DoStep(c, 0.0, 0.1, fmi2True);
                        fmi2FreeFMUstate(c, &fresh);
                    }
                }
                free(buf);
            }
            break;
        default: {
            fmi2Status v;
            fmi2Real rv;
            fmi2Boolean b;
            st = fmi2GetStatus(c, fmi2DoStepStatus, &v);
            fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &rv);
            fmi2GetBooleanStatus(c, fmi2Terminated, &b);
            break;
        }
        }
        if (st == fmi2OK) ok++; else err++;
    }
    for (int s = 0; s < SLOTS; s++) {
        for (int j = 0; j < SLOTS; j++)
            if (states[j] && owner[j] == live[s] && live[s]) fmi2FreeFMUstate(live[s], &states[j]);
        if (live[s]) fmi2FreeInstance(live[s]);
    }
    printf("calls %ld ok %ld refused %ld failures %d\n", calls, ok, err, failures);
    return failures ? 1 : 0;
}
