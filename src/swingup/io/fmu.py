"""FMI 2.0 co-simulation FMUs of a design: the controller, and the design model as a plant.

Simulink, OpenModelica, Dymola, FMPy and every other FMI tool import a *Functional Mock-up Unit*: a zip
archive with ``modelDescription.xml`` (the variables), the C sources and a compiled binary
(``binaries/linux64/<modelIdentifier>.so`` here, built with the system's C compiler against the FMI
2.0 headers that FMPy ships; ``pip install 'swingup[fmu]'``).

**The controller FMU** (:func:`write_controller_fmu`) is the C module of
:func:`swingup.io.c_controller.write_c_controller` behind the FMI 2.0 co-simulation interface: its
controller object, so the law is rendered from its one definition (:mod:`swingup.control.law`) and,
with an estimator, the rig-side estimator is the apparatus's (:mod:`swingup.io.c_estimator`).

* inputs: the measured state (named like the states, ``phi1, dphi1, x, dx``), or the encoder
  readings (``phi1_reading, x_reading``) and the drive's states it uses (``vsp``);
* outputs: the command (named like the inputs, ``u``), computed from the inputs at the current
  communication point (direct feedthrough), and with an estimator the estimate (``phi1_hat``, ...);
* tunable parameters: the saturation ``u_min_<input>``, ``u_max_<input>`` (default the design's bounds,
  else +-1.7976931348623157e308, no bound) and the rate limit ``du_max`` (units of the input per
  second; 0: none).

``fmi2DoStep(t, h)`` commits the period that starts at ``t`` (the estimator's memory, the last command
of the rate limit) with the inputs set at ``t``; ``h`` must be the controller's period (the design's
table step, 1 ms). A master that sets the inputs, reads the outputs and then steps reproduces the
zero-order hold of :func:`swingup.simulation.simulate`.

**The plant FMU** (:func:`write_plant_fmu`) is the design model (optionally with the speed loop,
:func:`swingup.models.actuator.with_speed_loop`) integrated by the RK4 step of the simulations
(:func:`swingup.models.integrators.rk4_step`, generated as C by CasADi): input the command, outputs
the states, fixed parameters the model's parameters, the start state ``x0_<state>`` and the largest
RK4 step ``max_step`` (default 1 ms; a communication step is split into equal steps no longer than
it).

Names that reach the XML and the C text are identifiers, checked when the model was built and again
here; free text (units, labels) is escaped as XML attribute text. The archive is written under a
temporary name and renamed.
"""

from __future__ import annotations

import datetime
import math
import os
import subprocess
import sys
import tempfile
import uuid
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import casadi as ca
import numpy as np

from .._util.files import atomic_open
from .._util.names import check_identifier
from ..codegen.compiler import compile_timeout, find_c_compiler, run_compiler
from ..errors import CCompilerError, CCompilerNotFoundError, ConfigError

NO_BOUND_VALUE = 1.7976931348623157e308
"""The start value of a saturation parameter without a bound (the largest double: no bound)."""


@dataclass(frozen=True)
class FmuFile:
    """A written FMU.

    Attributes
    ----------
    path : Path
    model_identifier : str
    guid : str
    inputs, outputs, parameters : tuple of str
        The variables' names.
    step : float, optional
        The communication step the FMU needs (the controller's period), ``None``: any.
    """

    path: Path
    model_identifier: str
    guid: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    parameters: tuple[str, ...]
    step: float | None = None


def fmi_headers() -> Path:
    """The folder of the FMI 2.0 headers (``fmi2Functions.h``, ...) that FMPy ships.

    Raises
    ------
    ConfigError
        FMPy is not installed.
    """
    try:
        import fmpy
    except ImportError:
        raise ConfigError("FMU export needs the FMI 2.0 headers that FMPy ships: pip install 'swingup[fmu]' (or pip install fmpy)") from None
    folder = Path(fmpy.__file__).parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise ConfigError(f"the FMPy installation has no FMI 2.0 headers in {folder}; reinstall fmpy")
    return folder


def fmi_platform() -> str:
    """The FMI 2.0 name of this machine's binary folder (``linux64``, ``darwin64``, ``win64``)."""
    bits = "64" if sys.maxsize > 2**32 else "32"
    if sys.platform.startswith("linux"):
        return "linux" + bits
    if sys.platform == "darwin":
        return "darwin64"
    if sys.platform == "win32":
        return "win" + bits
    raise ConfigError(f"FMU binaries are built for Linux, macOS and Windows, not {sys.platform}")


# ---------------------------------------------------------------------------------------------- variables
@dataclass(frozen=True)
class _Var:
    name: str
    causality: str  # input, output, parameter
    variability: str  # continuous, tunable, fixed
    start: float | None
    description: str
    initial: str | None = None


def _xml_variables(variables: Sequence[_Var]) -> str:
    lines = []
    for vr, v in enumerate(variables):
        attrs = f'name={quoteattr(v.name)} valueReference="{vr}" causality="{v.causality}" variability="{v.variability}"'
        if v.initial is not None:
            attrs += f' initial="{v.initial}"'
        attrs += f" description={quoteattr(v.description)}"
        real = "<Real/>" if v.start is None else f'<Real start="{float(v.start)!r}"/>'
        lines.append(f"    <ScalarVariable {attrs}>\n      {real}\n    </ScalarVariable>")
    return "\n".join(lines)


def _model_description(
    *,
    model_name: str,
    identifier: str,
    guid: str,
    description: str,
    variables: Sequence[_Var],
    sources: Sequence[str],
    output_dependencies: Sequence[int] | None,
    stop_time: float,
    step: float,
    variable_step: bool,
) -> str:
    """``modelDescription.xml`` (FMI 2.0, co-simulation): outputs in ModelStructure with their
    dependencies (``None``: no direct feedthrough), and every calculated output as an initial unknown."""
    from .._version import __version__

    idx = {i + 1: v for i, v in enumerate(variables)}
    outputs = [i for i, v in idx.items() if v.causality == "output"]
    deps = "" if output_dependencies is None else " ".join(str(i) for i in output_dependencies)
    out_lines = "\n".join(f'      <Unknown index="{i}" dependencies="{deps}"/>' for i in outputs)
    init_lines = "\n".join(f'      <Unknown index="{i}"/>' for i in outputs)
    files = "\n".join(f"        <File name={quoteattr(f)}/>" for f in sources)
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName={quoteattr(model_name)}
  guid={quoteattr(guid)}
  description={quoteattr(description)}
  generationTool={quoteattr(f"swingup {__version__}")}
  generationDateAndTime="{now}"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier={quoteattr(identifier)}
    canHandleVariableCommunicationStepSize="{'true' if variable_step else 'false'}"
    canNotUseMemoryManagementFunctions="false">
    <SourceFiles>
{files}
    </SourceFiles>
  </CoSimulation>
  <DefaultExperiment startTime="0.0" stopTime="{float(stop_time)!r}" stepSize="{float(step)!r}"/>
  <ModelVariables>
{_xml_variables(variables)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{out_lines}
    </Outputs>
    <InitialUnknowns>
{init_lines}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def _unique(variables: Sequence[_Var]) -> None:
    seen: dict[str, int] = {}
    for v in variables:
        if v.name in seen:
            raise ConfigError(f"two FMU variables are named {v.name!r} (a state, input or parameter name meets a generated one); rename it")
        seen[v.name] = 1


def _text(value: Any) -> str:
    """Free text for an XML attribute: printable characters only (quoteattr escapes the rest)."""
    return "".join(ch if ch.isprintable() else " " for ch in str(value))[:200]


def _described(name: str, label: str, unit: str) -> str:
    text = _text(label) if label and label != name else name
    return f"{text} [{_text(unit)}]" if unit else text


# ---------------------------------------------------------------------------------------------- the FMI wrapper
_FMI_COMMON = r"""
/* The FMI 2.0 co-simulation interface around {what}. Generated by swingup; do not edit. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include "fmi2Functions.h"
{includes}

#define GUID "{guid}"
#define NR {nr}

typedef struct {{
    const fmi2CallbackFunctions *cb;
    fmi2String name;
    fmi2Real r[NR];
    fmi2Real time;
    int stale;
    int started;
    int logging;
{fields}
}} Component;

static void say(Component *c, fmi2Status status, const char *category, const char *text)
{{
    if (c != NULL && c->cb != NULL && c->cb->logger != NULL && (c->logging || status != fmi2OK)) {{
        c->cb->logger(c->cb->componentEnvironment, c->name, status, category, "%s", text);
    }}
}}

{model}

/* ---------------------------------------------------------------- the interface */
const char *fmi2GetTypesPlatform(void) {{ return fmi2TypesPlatform; }}
const char *fmi2GetVersion(void) {{ return fmi2Version; }}

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories, const fmi2String categories[])
{{
    (void)nCategories;
    (void)categories;
    ((Component *)comp)->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID, fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean loggingOn)
{{
    Component *c;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) {{
        return NULL;
    }}
    if (fmuType != fmi2CoSimulation || fmuGUID == NULL || strcmp(fmuGUID, GUID) != 0) {{
        if (functions->logger != NULL) {{
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "error",
                              "this FMU is co-simulation only, of the GUID %s", GUID);
        }}
        return NULL;
    }}
    c = (Component *)functions->allocateMemory(1, sizeof(Component));
    if (c == NULL) {{
        return NULL;
    }}
    memset(c, 0, sizeof(Component));
    c->cb = functions;
    c->name = instanceName;
    c->logging = loggingOn ? 1 : 0;
    model_reset(c);
    return c;
}}

void fmi2FreeInstance(fmi2Component comp)
{{
    Component *c = (Component *)comp;
    if (c != NULL) {{
        c->cb->freeMemory(c);
    }}
}}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{{
    Component *c = (Component *)comp;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    c->time = startTime;
    c->stale = 1;
    return fmi2OK;
}}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {{ (void)comp; return fmi2OK; }}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{{
    Component *c = (Component *)comp;
    model_start(c);
    c->stale = 1;
    return fmi2OK;
}}

fmi2Status fmi2Terminate(fmi2Component comp) {{ (void)comp; return fmi2OK; }}

fmi2Status fmi2Reset(fmi2Component comp)
{{
    Component *c = (Component *)comp;
    model_reset(c);
    c->time = 0.0;
    return fmi2OK;
}}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{{
    Component *c = (Component *)comp;
    size_t i;
    if (c->stale) {{
        model_outputs(c);
        c->stale = 0;
    }}
    for (i = 0; i < nvr; ++i) {{
        if (vr[i] >= NR) {{
            say(c, fmi2Error, "error", "fmi2GetReal: unknown value reference");
            return fmi2Error;
        }}
        value[i] = c->r[vr[i]];
    }}
    return fmi2OK;
}}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{{
    Component *c = (Component *)comp;
    size_t i;
    for (i = 0; i < nvr; ++i) {{
        if (vr[i] >= NR || !model_settable(vr[i])) {{
            say(c, fmi2Error, "error", "fmi2SetReal: not an input or parameter");
            return fmi2Error;
        }}
        c->r[vr[i]] = value[i];
    }}
    model_changed(c);
    c->stale = 1;
    return fmi2OK;
}}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{{
    Component *c = (Component *)comp;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!(communicationStepSize > 0.0)) {{
        say(c, fmi2Error, "error", "fmi2DoStep: the communication step must be > 0");
        return fmi2Error;
    }}
    if (!model_step(c, currentCommunicationPoint, communicationStepSize)) {{
        return fmi2Error;
    }}
    c->time = currentCommunicationPoint + communicationStepSize;
    c->stale = 1;
    return fmi2OK;
}}

static fmi2Status unsupported(fmi2Component comp, const char *what)
{{
    say((Component *)comp, fmi2Error, "error", what);
    return fmi2Error;
}}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{{ (void)vr; (void)value; return nvr ? unsupported(comp, "this FMU has no Integer variables") : fmi2OK; }}
fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{{ (void)vr; (void)value; return nvr ? unsupported(comp, "this FMU has no Boolean variables") : fmi2OK; }}
fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{{ (void)vr; (void)value; return nvr ? unsupported(comp, "this FMU has no String variables") : fmi2OK; }}
fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{{ (void)vr; (void)value; return nvr ? unsupported(comp, "this FMU has no Integer variables") : fmi2OK; }}
fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{{ (void)vr; (void)value; return nvr ? unsupported(comp, "this FMU has no Boolean variables") : fmi2OK; }}
fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{{ (void)vr; (void)value; return nvr ? unsupported(comp, "this FMU has no String variables") : fmi2OK; }}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *state)
{{ (void)state; return unsupported(comp, "fmi2GetFMUstate: not supported (canGetAndSetFMUstate is false)"); }}
fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state)
{{ (void)state; return unsupported(comp, "fmi2SetFMUstate: not supported"); }}
fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *state)
{{ (void)state; return unsupported(comp, "fmi2FreeFMUstate: not supported"); }}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t *size)
{{ (void)state; (void)size; return unsupported(comp, "fmi2SerializedFMUstateSize: not supported"); }}
fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte serializedState[], size_t size)
{{ (void)state; (void)serializedState; (void)size; return unsupported(comp, "fmi2SerializeFMUstate: not supported"); }}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size, fmi2FMUstate *state)
{{ (void)serializedState; (void)size; (void)state; return unsupported(comp, "fmi2DeSerializeFMUstate: not supported"); }}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return unsupported(comp, "fmi2GetDirectionalDerivative: not supported");
}}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{{ (void)vr; (void)nvr; (void)order; (void)value; return unsupported(comp, "fmi2SetRealInputDerivatives: not supported"); }}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{{ (void)vr; (void)nvr; (void)order; (void)value; return unsupported(comp, "fmi2GetRealOutputDerivatives: not supported"); }}
fmi2Status fmi2CancelStep(fmi2Component comp) {{ return unsupported(comp, "fmi2CancelStep: the step is not asynchronous"); }}
fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value)
{{ (void)s; (void)value; return unsupported(comp, "fmi2GetStatus: the step is not asynchronous"); }}
fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value)
{{
    Component *c = (Component *)comp;
    if (s == fmi2LastSuccessfulTime) {{
        *value = c->time;
        return fmi2OK;
    }}
    return unsupported(comp, "fmi2GetRealStatus: the step is not asynchronous");
}}
fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value)
{{ (void)s; (void)value; return unsupported(comp, "fmi2GetIntegerStatus: the step is not asynchronous"); }}
fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value)
{{ (void)s; (void)value; return unsupported(comp, "fmi2GetBooleanStatus: the step is not asynchronous"); }}
fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value)
{{ (void)s; (void)value; return unsupported(comp, "fmi2GetStringStatus: the step is not asynchronous"); }}
"""


def _c_list(values: Sequence[float]) -> str:
    return ", ".join(repr(float(v)) for v in values) if len(values) else "0.0"


def _build(identifier: str, workdir: Path, sources: Sequence[Path], xml: str, out: Path) -> None:
    """Compile the sources into ``binaries/<platform>/<identifier>.so`` and zip the FMU to ``out``."""
    cc = find_c_compiler()
    if not cc:
        raise CCompilerNotFoundError("an FMU needs a compiled binary: set $CC or install cc, gcc or clang")
    plat = fmi_platform()
    ext = {"darwin64": ".dylib"}.get(plat, ".dll" if plat.startswith("win") else ".so")
    binary = workdir / "binaries" / plat / f"{identifier}{ext}"
    binary.parent.mkdir(parents=True)
    cmd = [*cc, "-O2", "-std=c99", "-ffp-contract=off", "-fPIC", "-shared", "-I", str(fmi_headers()), "-I", str(workdir / "sources"),
           "-o", str(binary), *map(str, sources), "-lm"]
    try:
        proc = run_compiler(cmd, timeout=compile_timeout())
    except subprocess.TimeoutExpired:
        raise CCompilerError(f"the C compiler did not finish the FMU within {compile_timeout():g} s (raise SWINGUP_COMPILE_TIMEOUT)") from None
    except OSError as exc:
        raise CCompilerNotFoundError(f"could not run the C compiler {cc[0]!r}: {exc}") from exc
    if proc.returncode != 0 or not binary.is_file():
        raise CCompilerError(f"compiling the FMU failed:\n{proc.stderr.strip()}")
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(out, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml)
        z.write(binary, f"binaries/{plat}/{binary.name}")
        for src in sorted((workdir / "sources").iterdir()):
            z.write(src, f"sources/{src.name}")


def _check_identifier(identifier: str) -> str:
    try:
        return check_identifier(identifier, "model identifier", error=ConfigError)
    except ConfigError:
        raise ConfigError(f"the FMU's model identifier (--prefix) must be a C identifier, got {identifier!r}") from None


# ---------------------------------------------------------------------------------------------- the controller
def write_controller_fmu(
    tables: Any,
    path: str | os.PathLike[str],
    *,
    identifier: str = "swingup_controller",
    u_min: Any = None,
    u_max: Any = None,
    du_max: float | None = None,
    estimator: Any = None,
    t_end: float | None = None,
    name: str | None = None,
) -> FmuFile:
    """Write the controller as an FMI 2.0 co-simulation FMU (module notes).

    Parameters
    ----------
    tables : TwoDofController, DesignTables or mapping
        As for :func:`swingup.io.c_controller.write_c_controller` (names and units are read from it).
    path : path-like
        The ``.fmu`` file.
    identifier : str
        The model identifier: the binary's name and the C prefix (a C identifier).
    u_min, u_max : array_like, optional
        Default of the saturation parameters (default: the bounds of ``tables``).
    du_max : float, optional
        Default of the rate-limit parameter (default 0: none).
    estimator : RigEstimator, optional
        The rig-side estimator: the inputs are then the readings (and the drive's states).
    t_end : float, optional
        The default experiment's stop time (default: the horizon plus 2 s).
    name : str, optional
        The model name (free text; default the identifier).

    Raises
    ------
    ConfigError
        FMPy's headers missing, an identifier that is not a C identifier, colliding variable names.
    CCompilerNotFoundError, CCompilerError
        No C compiler, or the build failed.
    """
    from .c_controller import write_c_controller

    ident = _check_identifier(identifier)
    out = Path(path)
    if out.suffix != ".fmu":
        raise ConfigError(f"an FMU file ends in .fmu, got {str(out)!r}")
    with tempfile.TemporaryDirectory(prefix="swingup-fmu-") as tmp:
        work = Path(tmp)
        src = work / "sources"
        mod = write_c_controller(tables, src, prefix=ident, u_min=u_min, u_max=u_max, du_max=du_max, estimator=estimator)
        from .c_controller import _controller_of, _declared_units, _get, _names

        ctrl = _controller_of(tables, u_min, u_max)
        src_names = tables if not hasattr(tables, "sample") else {}
        state_names = _names(_get(src_names, "state_names"), mod.n_states, "state", "x")
        input_names = _names(_get(src_names, "input_names"), mod.n_inputs, "input", "u")
        s_units = _declared_units(src_names, "states", state_names)
        i_units = _declared_units(src_names, "inputs", input_names)
        variables: list[_Var] = []
        x0 = ctrl.x_ref[0]
        if estimator is None:
            for s, unit, v in zip(state_names, s_units, x0, strict=True):
                variables.append(_Var(s, "input", "continuous", float(v), _described(s, f"measured {s}", unit)))
        else:
            pos = {s: i for i, s in enumerate(state_names)}
            for s in estimator.readings:
                variables.append(_Var(f"{s}_reading", "input", "continuous", float(x0[pos[s]]), f"encoder reading of {s} [{_text(s_units[pos[s]])}]"))
            for s in estimator.drive_states:
                variables.append(_Var(s, "input", "continuous", float(x0[pos[s]]) if s in pos else 0.0, f"the drive's {s}"))
        n_in = len(variables)
        for s, unit in zip(input_names, i_units, strict=True):
            variables.append(_Var(s, "output", "continuous", None, _described(s, f"command {s}", unit)))
        n_hat = mod.n_states if estimator is not None else 0
        for s in state_names[:n_hat]:
            variables.append(_Var(f"{s}_hat", "output", "continuous", None, f"the state {s} the law used (the estimate)"))
        lo = ctrl.u_min if ctrl.u_min is not None else np.full(mod.n_inputs, -NO_BOUND_VALUE)
        hi = ctrl.u_max if ctrl.u_max is not None else np.full(mod.n_inputs, NO_BOUND_VALUE)
        for s, v, unit in zip(input_names, lo, i_units, strict=True):
            variables.append(_Var(f"u_min_{s}", "parameter", "tunable", float(max(v, -NO_BOUND_VALUE)), f"lower bound of {s} [{_text(unit)}]", "exact"))
        for s, v, unit in zip(input_names, hi, i_units, strict=True):
            variables.append(_Var(f"u_max_{s}", "parameter", "tunable", float(min(v, NO_BOUND_VALUE)), f"upper bound of {s} [{_text(unit)}]", "exact"))
        variables.append(_Var("du_max", "parameter", "tunable", float(du_max or 0.0), "rate limit of the command per second (0: none)", "exact"))
        _unique(variables)
        m = mod.n_inputs
        o_u, o_hat = n_in, n_in + m
        p_lo = o_hat + n_hat
        p_hi, p_du = p_lo + m, p_lo + 2 * m
        guid = "{" + str(uuid.uuid4()) + "}"
        P = ident.upper()
        model = f"""
static int model_settable(fmi2ValueReference vr) {{ return vr < {n_in}u || vr >= {p_lo}u; }}

static void model_reset(Component *c)
{{
    static const fmi2Real start[NR] = {{{_c_list([v.start if v.start is not None else 0.0 for v in variables])}}};
    memcpy(c->r, start, sizeof(start));
    {ident}_controller_init(&c->ctrl);
    c->stale = 1;
    c->started = 0;
}}

static void model_changed(Component *c)
{{
    {ident}_controller_set_limits(&c->ctrl, c->r + {p_lo}, c->r + {p_hi}, c->r[{p_du}]);
}}

static void model_start(Component *c) {{ model_changed(c); }}

static void model_outputs(Component *c)
{{
    {ident}_controller trial = c->ctrl;  /* the outputs at the current point; DoStep commits them */
    {ident}_real xhat[{P}_N_STATES];
    {ident}_controller_step(&trial, c->time, c->r, c->r + {o_u}, xhat);
    {f'memcpy(c->r + {o_hat}, xhat, sizeof(xhat));' if n_hat else '(void)xhat;'}
}}

static int model_step(Component *c, fmi2Real t, fmi2Real h)
{{
    {ident}_real xhat[{P}_N_STATES];
    if (fabs(h - {P}_PERIOD) > 1e-9 * {P}_PERIOD) {{
        say(c, fmi2Error, "error", "fmi2DoStep: the controller runs at its period; use the communication step of the default experiment");
        return 0;
    }}
    {ident}_controller_step(&c->ctrl, t, c->r, c->r + {o_u}, xhat);
    {f'memcpy(c->r + {o_hat}, xhat, sizeof(xhat));' if n_hat else '(void)xhat;'}
    return 1;
}}
"""
        wrapper = _FMI_COMMON.format(
            what=f"the swingup controller {ident}", includes=f'#include "{ident}_controller.h"', guid=guid, nr=len(variables),
            fields=f"    {ident}_controller ctrl;", model=model,
        )
        fmi_c = src / f"{ident}_fmi2.c"
        fmi_c.write_text(wrapper)
        sources = [mod.source, *mod.extra_sources, fmi_c]
        horizon = float(ctrl.t[-1])
        xml = _model_description(
            model_name=_text(name or ident), identifier=ident, guid=guid,
            description=f"2-DOF swing-up controller (feed-forward + time-varying LQR{', ' + estimator.name + ' estimator' if estimator else ''})",
            variables=variables, sources=[p.name for p in sources], output_dependencies=list(range(1, n_in + 1)),
            stop_time=horizon + 2.0 if t_end is None else t_end, step=mod.period, variable_step=False,
        )
        _build(ident, work, sources, xml, out)
    return FmuFile(out, ident, guid, tuple(v.name for v in variables if v.causality == "input"),
                   tuple(v.name for v in variables if v.causality == "output"),
                   tuple(v.name for v in variables if v.causality == "parameter"), mod.period)


# ---------------------------------------------------------------------------------------------- the plant
def write_plant_fmu(
    system: Any,
    path: str | os.PathLike[str],
    *,
    identifier: str = "swingup_plant",
    x0: Any = None,
    max_step: float = 1e-3,
    t_end: float = 4.0,
    name: str | None = None,
) -> FmuFile:
    """Write a plant model as an FMI 2.0 co-simulation FMU (module notes).

    Parameters
    ----------
    system : System
        The design model (a speed-loop model brings its drive: input the commanded acceleration,
        the set-point ``vsp`` a state).
    path : path-like
        The ``.fmu`` file.
    identifier : str
        The model identifier (a C identifier).
    x0 : array_like, optional
        The default start state (default zeros).
    max_step : float
        The largest RK4 step (s); a communication step is split into equal steps no longer than it.
    t_end : float
        The default experiment's stop time (s).
    name : str, optional
        The model name (free text; default the system's name).

    Raises
    ------
    ConfigError
        As :func:`write_controller_fmu`; a ``max_step`` that is not positive.
    """
    from ..models.integrators import rk4_step

    ident = _check_identifier(identifier)
    out = Path(path)
    if out.suffix != ".fmu":
        raise ConfigError(f"an FMU file ends in .fmu, got {str(out)!r}")
    if not (isinstance(max_step, (int, float)) and math.isfinite(max_step) and max_step > 0):
        raise ConfigError(f"max_step must be a positive number of seconds, got {max_step!r}")
    n, m = system.n_states, system.n_inputs
    start = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float).reshape(-1)
    if start.shape != (n,):
        raise ConfigError(f"x0 needs {n} entries ({', '.join(system.state_names)}), got {start.size}")
    for nm in (*system.state_names, *system.input_names, *system.param_names):
        check_identifier(nm, "name", error=ConfigError)
    xs, us = ca.SX.sym("x", n), ca.SX.sym("u", m)
    ps, hs = ca.SX.sym("p", int(system.p_sym.numel())), ca.SX.sym("h")
    f = system.casadi_f
    step = ca.Function(f"{ident}_rk4", [xs, us, ps, hs], [ca.densify(rk4_step(lambda c, xx: f(xx, us, ps), xs, hs))], ["x", "u", "p", "h"], ["x_next"])
    variables: list[_Var] = []
    for st in system.inputs:
        variables.append(_Var(st.name, "input", "continuous", 0.0, _described(st.name, st.label, st.unit)))
    for st in system.states:
        variables.append(_Var(st.name, "output", "continuous", None, _described(st.name, st.label, st.unit)))
    for k, v in zip(system.param_names, system.param_values, strict=True):
        variables.append(_Var(k, "parameter", "fixed", float(v), f"model parameter {k}", "exact"))
    for st, v in zip(system.states, start, strict=True):
        variables.append(_Var(f"x0_{st.name}", "parameter", "fixed", float(v), f"start value of {st.name}", "exact"))
    variables.append(_Var("max_step", "parameter", "fixed", float(max_step), "largest RK4 step [s]", "exact"))
    _unique(variables)
    o_x, o_p = m, m + n
    o_x0, o_h = o_p + int(system.p_sym.numel()), o_p + int(system.p_sym.numel()) + n
    guid = "{" + str(uuid.uuid4()) + "}"
    with tempfile.TemporaryDirectory(prefix="swingup-fmu-") as tmp:
        work = Path(tmp)
        src = work / "sources"
        src.mkdir()
        cg = ca.CodeGenerator(f"{ident}_model.c", {"with_header": True, "casadi_real": "double", "casadi_int": "long int", "verbose": False})
        cg.add(step)
        cg.generate(str(src) + "/")
        text = (src / f"{ident}_model.c").read_text()
        quiet = '#if defined(__GNUC__)\n#pragma GCC diagnostic ignored "-Wunused-parameter"\n#endif\n'
        (src / f"{ident}_model.c").write_text(f"/* {ident}_model: one RK4 step of the plant model, generated by CasADi. Do not edit. */\n" + quiet + text)
        model = f"""
#define N_STATES {n}
static int model_settable(fmi2ValueReference vr) {{ return vr < {o_x}u || vr >= {o_p}u; }}

static void model_reset(Component *c)
{{
    static const fmi2Real start[NR] = {{{_c_list([v.start if v.start is not None else 0.0 for v in variables])}}};
    memcpy(c->r, start, sizeof(start));
    memcpy(c->r + {o_x}, c->r + {o_x0}, N_STATES * sizeof(fmi2Real));
}}

static void model_changed(Component *c) {{ (void)c; }}

static void model_start(Component *c) {{ memcpy(c->r + {o_x}, c->r + {o_x0}, N_STATES * sizeof(fmi2Real)); }}

static void model_outputs(Component *c) {{ (void)c; }}

static int model_step(Component *c, fmi2Real t, fmi2Real h)
{{
    const fmi2Real hmax = c->r[{o_h}];
    long int k, steps = (long int)ceil(h / hmax - 1e-9);
    fmi2Real hs, x[N_STATES];
    const fmi2Real *arg[{max(4, step.sz_arg())}];
    fmi2Real *res[{max(1, step.sz_res())}];
    long int iw[{max(1, step.sz_iw())}];
    fmi2Real w[{max(1, step.sz_w())}];
    (void)t;
    if (!(hmax > 0.0)) {{
        say(c, fmi2Error, "error", "max_step must be > 0");
        return 0;
    }}
    if (steps < 1) {{
        steps = 1;
    }}
    hs = h / (fmi2Real)steps;
    for (k = 0; k < steps; ++k) {{
        memcpy(x, c->r + {o_x}, sizeof(x));
        arg[0] = x;
        arg[1] = c->r;
        arg[2] = c->r + {o_p};
        arg[3] = &hs;
        res[0] = c->r + {o_x};
        {ident}_rk4(arg, res, iw, w, 0);
    }}
    return 1;
}}
"""
        wrapper = _FMI_COMMON.format(
            what=f"the plant model {ident}", includes=f'#include "{ident}_model.h"', guid=guid, nr=len(variables), fields="", model=model,
        )
        fmi_c = src / f"{ident}_fmi2.c"
        fmi_c.write_text(wrapper)
        sources = [src / f"{ident}_model.c", fmi_c]
        xml = _model_description(
            model_name=_text(name or system.name), identifier=ident, guid=guid,
            description=f"plant model {_text(system.name)} (RK4 steps of at most max_step)",
            variables=variables, sources=[p.name for p in sources], output_dependencies=None,
            stop_time=t_end, step=max_step, variable_step=True,
        )
        _build(ident, work, sources, xml, out)
    return FmuFile(out, ident, guid, tuple(v.name for v in variables if v.causality == "input"),
                   tuple(v.name for v in variables if v.causality == "output"),
                   tuple(v.name for v in variables if v.causality == "parameter"), None)
