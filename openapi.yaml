openapi: 3.1.0
info:
  title: ctaflow
  version: 0.1.0
  description: |
    ctaflow measures pulsatile aortic blood flow from ECG-gated (4D) CT angiography:
    a client posts an area table, the cross-sectional area S(t, x) of a vessel segment
    at several phases of one cardiac cycle and several positions along its centerline,
    and the service queues an analysis that reconstructs the flow Q(t, x) with the
    block method (two distal blocks must agree on the flow through their common section,
    with a mean flow inside physiological bounds), identifying the wave-speed parameter
    alpha along the way. Analyses run in the background; their status, a summary and the
    full result (flow curves, Reynolds and Womersley numbers, the alpha scan and the
    feasible set) are read back by id, and the flow curves are also served as CSV.
    Results state honestly when alpha is not identified by the data: `diagnostics.identified`
    is false and `warnings` say so when the optimum sits on an edge of the feasible set
    (fixed by the priors rather than measured), when the consistency functional is flat,
    when the fit leaves the data unexplained or when the solution is near-sonic; when the
    mathematics gives no answer at all, `status` and `reason` say why instead of a number.

    Every error is an RFC 9457 problem document (`application/problem+json`), a
    request timeout (408) included. Every response carries an
    `X-Request-Id` header (the client's own, if it sent one). A method a route does not
    accept is answered 405 with an `Allow` header. On any route, a request target over
    16 KiB is answered 414 and a path that is not UTF-8 once percent-decoded 400, both
    as problem documents; a problem's `detail` quotes what the client sent by a bounded
    prefix (at most 4096 characters, a `field` at most 256).
servers:
  - url: http://127.0.0.1:8080
security:
  - bearerAuth: []
tags:
  - name: analyses
    description: Queue, read, list and cancel flow analyses.
  - name: operations
    description: Liveness, readiness and metrics.
  - name: studies
    description: Upload (zip, form), list, summarise and delete DICOM studies.
  - name: dicomweb
    description: DICOMweb (PS3.18) STOW-RS, QIDO-RS and WADO-RS for PACS and viewers.
  - name: reports
    description: >-
      What goes back to the PACS: the PDF report, the DICOM Comprehensive SR and Encapsulated
      PDF of a finished study analysis, and their deliveries to the configured destinations.
  - name: dashboard
    description: The web dashboard's page and assets.
  - name: patients
    description: >-
      A patient's studies and analyses side by side, by Patient ID (0010,0020): the trend of
      the pulse-wave velocity and the peak flow over the study dates.
  - name: plan
    description: >-
      Before the scan: the precision a CT protocol will give on a model vessel (the robust
      method's own precision under the area errors such images carry).
paths:
  /:
    get:
      tags: [dashboard]
      operationId: getDashboard
      summary: The web dashboard
      description: >-
        Plain HTML; the page and its assets hold no data and need no token. Every data call
        the page makes sends the token the user enters (kept in sessionStorage).
      security: []
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The dashboard page.
          content:
            text/html:
              schema:
                type: string
  /assets/style.css:
    get:
      tags: [dashboard]
      operationId: getDashboardStyle
      summary: The dashboard's style sheet
      security: []
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: CSS.
          content:
            text/css:
              schema:
                type: string
  /assets/app.js:
    get:
      tags: [dashboard]
      operationId: getDashboardScript
      summary: The dashboard's script
      security: []
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: JavaScript.
          content:
            text/javascript:
              schema:
                type: string
  /assets/plan.js:
    get:
      tags: [dashboard]
      operationId: getDashboardPlanScript
      summary: The dashboard's protocol planner
      security: []
      responses:
        '200':
          description: JavaScript.
          content:
            text/javascript:
              schema:
                type: string
        '414':
          $ref: '#/components/responses/UriTooLong'
  /healthz:
    get:
      tags: [operations]
      operationId: getHealth
      summary: Liveness probe
      description: Always answers 200 while the process serves HTTP. Needs no token.
      security: []
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The process is alive.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
  /readyz:
    get:
      tags: [operations]
      operationId: getReadiness
      summary: Readiness probe
      description: >-
        200 when the database is reachable and every migration is applied, 503 otherwise.
        Needs no token.
      security: []
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: Ready to accept analyses.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Ready'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          description: The database is not reachable or not migrated.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /metrics:
    get:
      tags: [operations]
      operationId: getMetrics
      security:
        - bearerAuth: [ctaflow.admin]
      summary: Prometheus metrics
      description: >-
        Prometheus text exposition format (version 0.0.4): HTTP request counts and
        durations by route, job durations, and the gauge `ctaflow_analyses` of analyses
        by status (refreshed on every scrape). The body is empty when the metrics
        recorder is not installed.
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: Metrics in the Prometheus text exposition format.
          content:
            text/plain:
              schema:
                type: string
              example: |
                # TYPE ctaflow_analyses gauge
                ctaflow_analyses{status="queued"} 0
                ctaflow_analyses{status="succeeded"} 12
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/patients/{patient_id}/analyses:
    parameters:
      - name: patient_id
        in: path
        required: true
        description: >-
          The Patient ID (0010,0020) as the studies carry it (1-64 characters, not only dots
          and spaces; percent-encode what a path segment cannot hold).
        schema: {type: string, minLength: 1, maxLength: 64, pattern: '[^.\s]'}
        example: CTAFLOW-PHANTOM
    get:
      tags: [patients]
      operationId: getPatientAnalyses
      security:
        - bearerAuth: [ctaflow.read]
      summary: One patient's studies and their analyses, oldest study first
      description: >-
        The stored studies whose instances carry this Patient ID, oldest Study Date first (studies
        without one last, in the order they were stored), each with its analyses
        (oldest first) and what a trend reads off each: the verdict, its headline, the
        pulse-wave velocity with its 90 % interval and the peak flow with its band (the
        verdict's own `wave_speed_m_s` and `peak_flow_ml_s`). The Patient ID is the only
        patient attribute served; names and birth dates are not. At most 500 studies and 200
        analyses per study.
      responses:
        '200':
          description: The patient's studies and analyses.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PatientAnalyses'
        '400':
          $ref: '#/components/responses/BadRequest'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          description: No stored study carries this Patient ID.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/plan:
    post:
      tags: [plan]
      operationId: planProtocol
      security:
        - bearerAuth: [ctaflow.read]
      summary: What accuracy a CT protocol will give, before the scan
      description: >-
        Puts the protocol on the model vessel (a 4 cm² descending aorta carrying 80 cm³/s with
        the published physiological inflow, reflection 0.5) and evaluates the robust method's
        precision on its noise-free table under the area errors the protocol's images will
        state, times the efficiency measured against rendered studies: the expected SD of the
        wave speed and of the pulsatile flow, the floor of what the phases cannot hold, the
        probability of a "measured" verdict, the shortest segment and the fewest phases that
        reach 90 %, and the single change that helps most. The same as `ctaflow plan --json`.
        Takes about 0.2 s for one wave speed, about a second for a range.
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/Protocol'
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The plan.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Plan'
        '400':
          $ref: '#/components/responses/BadRequest'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '413':
          description: The body exceeds 16 KiB.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: >-
            A value no scanner has (the problem's `field` names it, e.g. `phases`), or a
            document of the wrong shape.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
  /v1/analyses:
    get:
      tags: [analyses]
      operationId: listAnalyses
      security:
        - bearerAuth: [ctaflow.read]
      summary: List analyses, newest first
      description: >-
        Pages through analyses in descending id order (ids are UUIDv7, so newest first).
        Items carry no `result`; read one analysis for that. Pass `next_cursor` back as
        `cursor` for the next (older) page.
      parameters:
        - name: status
          in: query
          required: false
          description: Only analyses with this status.
          schema:
            $ref: '#/components/schemas/JobStatus'
        - name: limit
          in: query
          required: false
          description: Page size.
          schema:
            type: integer
            minimum: 1
            maximum: 500
            default: 50
        - name: cursor
          in: query
          required: false
          description: >-
            The `next_cursor` of the previous page (an analysis id); only analyses with a
            smaller (older) id are listed. Anything but an analysis id is refused (400,
            field `cursor`).
          schema:
            type: string
            format: uuid
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: One page of analyses.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/AnalysisList'
        '400':
          description: >-
            A query parameter is not valid: an unknown `status` (field `status`), a `limit`
            outside 1-500 (field `limit`), a `cursor` that is not an analysis id (field
            `cursor`), or a value that is not of the right type.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
    post:
      tags: [analyses]
      operationId: createAnalysis
      security:
        - bearerAuth: [ctaflow.write]
      summary: Queue an area-table analysis
      description: >-
        Validates the area table and the options with the engine's own rules and queues
        the analysis; the response is the queued analysis, with its URL in `Location`
        (or, when an identical analysis is queued or running, that one with 200).
        The body is either JSON (an `AreaTableInput`) or CSV (`text/csv`, with the heart
        rate and the options in the query string). A request without `Content-Type` is
        read as JSON. Validation errors name the value at fault in `field`
        (e.g. `areas.areas_cm2[3][7]`, `options.harmonics`).
      parameters:
        - $ref: '#/components/parameters/AllowDuplicate'
        - name: heart_rate_bpm
          in: query
          required: false
          description: >-
            Heart rate, beats per minute (20-250). Required with a `text/csv` body; ignored
            with a JSON body (the table carries its own).
          schema:
            type: number
            minimum: 20
            maximum: 250
          example: 72
        - name: options
          in: query
          required: false
          description: >-
            Analysis options as a JSON object (URL-encoded). With a `text/csv` body they are
            the options; with a JSON body they are merged under the body's `options` (a field
            given in both takes the body's value). Omitted: every default.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/AnalysisOptions'
              example:
                harmonics: 3
                report_fractions: [0.5]
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/AreaTableInput'
            examples:
              tiny:
                summary: Eight phases at three positions over a 2 cm segment
                value:
                  areas:
                    heart_rate_bpm: 72
                    phases: [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875]
                    positions_cm: [0.0, 1.0, 2.0]
                    areas_cm2:
                      - [5.3, 4.988, 4.634]
                      - [5.312, 5.051, 4.737]
                      - [5.0, 4.782, 4.54]
                      - [4.688, 4.504, 4.331]
                      - [4.7, 4.468, 4.266]
                      - [4.888, 4.528, 4.209]
                      - [5.0, 4.562, 4.161]
                      - [5.112, 4.716, 4.324]
                  options:
                    harmonics: 3
                    report_fractions: [0.1, 0.5, 0.9]
          text/csv:
            schema:
              type: string
              description: >-
                UTF-8 CSV with a header line naming the columns `phase,position_cm,area_cm2`
                (other columns are ignored; lines starting with `#` are comments; cells are
                trimmed). One row per (phase, position): `phase` is the fraction of the R-R
                interval in [0, 1), `position_cm` the position along the centerline in cm
                (x = 0 nearest the heart), `area_cm2` the cross-sectional area in cm².
                Rows may come in any order but must form a complete grid without duplicates;
                at most 100,000 rows (the table's limits apply).
            example: |
              phase,position_cm,area_cm2
              0.0,0.0,5.3
              0.0,1.0,4.988
              0.0,2.0,4.634
              0.125,0.0,5.312
              0.125,1.0,5.051
              0.125,2.0,4.737
              0.25,0.0,5.0
              0.25,1.0,4.782
              0.25,2.0,4.54
              0.375,0.0,4.688
              0.375,1.0,4.504
              0.375,2.0,4.331
              0.5,0.0,4.7
              0.5,1.0,4.468
              0.5,2.0,4.266
              0.625,0.0,4.888
              0.625,1.0,4.528
              0.625,2.0,4.209
              0.75,0.0,5.0
              0.75,1.0,4.562
              0.75,2.0,4.161
              0.875,0.0,5.112
              0.875,1.0,4.716
              0.875,2.0,4.324
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: >-
            An identical analysis is already queued or running (and `allow_duplicate` is not
            true): that one, with its URL in `Location`; nothing new is queued.
          headers:
            Location:
              description: The analysis' URL, `/v1/analyses/{id}`.
              schema:
                type: string
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Analysis'
        '202':
          description: The analysis is queued.
          headers:
            Location:
              description: The analysis' URL, `/v1/analyses/{id}`.
              schema:
                type: string
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Analysis'
        '400':
          description: >-
            Malformed JSON (body or `options` parameter), a query parameter of the wrong
            type or outside its range (`heart_rate_bpm` outside 20-250 is refused with either
            body), a CSV body that is not UTF-8, or a body that cannot be read.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '413':
          description: >-
            The body exceeds the configured limit (`--max-body-bytes`, 16 MiB by default);
            a declared `Content-Length` over it is refused at once, before the body is read.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: The content type is neither `application/json` nor `text/csv`.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: >-
            Well-formed but not valid: a document of the wrong shape (unknown or missing
            fields, wrong types), a CSV body without `heart_rate_bpm` (field
            `heart_rate_bpm`), a table that breaks the rules (non-increasing phases or
            positions, a ragged grid, a non-positive area, a heart rate outside 20-250 bpm,
            too few phases for the harmonics, a segment shorter than two blocks), options out
            of range, or a rule across fields the schema cannot state (one row of
            `areas_cm2` per phase and one value per position, `wave_speed_min_cm_s` below
            `wave_speed_max_cm_s`, `mean_flow_min_cm3_s` below `mean_flow_max_cm3_s`, the
            work budget). `field` names the value at fault when known.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/analyses/{id}:
    parameters:
      - $ref: '#/components/parameters/AnalysisId'
    get:
      tags: [analyses]
      operationId: getAnalysis
      security:
        - bearerAuth: [ctaflow.read]
      summary: Read one analysis
      description: >-
        The analysis' status and progress; once it has succeeded, also the engine's
        result under `result`, except its two largest parts, which are resources of their
        own: the flow field (`links.flow_field`) and a study analysis' contours
        (`links.contours`). A failed analysis carries its problem under `error`.
        The response has an `ETag`; a poller that sends it back in `If-None-Match`
        gets 304 without a body while nothing has changed. A finished analysis is served
        from memory, compressed once per version (gzip or br, as negotiated); a change made
        through another server of a cluster shows within a second.
      parameters:
        - name: If-None-Match
          in: header
          required: false
          description: An ETag from an earlier response.
          schema:
            type: string
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The analysis.
          headers:
            ETag:
              description: Changes whenever the analysis changes.
              schema:
                type: string
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Analysis'
        '304':
          description: Not modified since the ETag given in If-None-Match.
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
    delete:
      tags: [analyses]
      operationId: deleteAnalysis
      security:
        - bearerAuth: [ctaflow.admin]
      summary: Delete an analysis
      description: >-
        Removes the analysis with its result and its report deliveries (pending ones are not
        sent); afterwards it is 404. A queued analysis is removed before any worker takes it.
        A running one cannot be deleted (409): cancel it (`POST /v1/analyses/{id}/cancel`)
        and delete it once it has stopped. Reports already delivered to a PACS stay there.
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '204':
          description: Deleted.
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: The analysis is running; cancel it first.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/analyses/{id}/cancel:
    parameters:
      - $ref: '#/components/parameters/AnalysisId'
    post:
      tags: [analyses]
      operationId: cancelAnalysis
      security:
        - bearerAuth: [ctaflow.write]
      summary: Cancel an analysis
      description: >-
        A queued analysis is canceled at once (200). For a running one, cancellation is
        requested (202): the worker stops at its next check and the analysis ends
        `canceled` (a requested cancel wins over the outcome). An analysis that has
        already finished (succeeded, failed or canceled) cannot be canceled (409). The
        analysis stays readable; `DELETE /v1/analyses/{id}` removes it.
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: Canceled; the analysis is now `canceled`.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Analysis'
        '202':
          description: The analysis is running; cancellation is requested (`cancel_requested` is true).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Analysis'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: The analysis has already finished.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/analyses/{id}/curves.csv:
    parameters:
      - $ref: '#/components/parameters/AnalysisId'
    get:
      tags: [analyses]
      operationId: getAnalysisCurves
      security:
        - bearerAuth: [ctaflow.read]
      summary: Flow curves as CSV
      description: >-
        One row per time sample of one cardiac cycle (t = 0 and t = T both included), with
        the columns `t_s` (s), `inlet_flow_cm3_s` (cm³/s), one `flow_cm3_s_at_<x>cm` per
        reported position (cm³/s), and `sensitivity_s` (s; empty where P = dQ/dalpha is
        not unique). Served as an attachment named `<id>-curves.csv`.
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The flow curves.
          headers:
            Content-Disposition:
              description: '`attachment; filename="<id>-curves.csv"`'
              schema:
                type: string
          content:
            text/csv:
              schema:
                type: string
              example: |
                t_s,inlet_flow_cm3_s,flow_cm3_s_at_0.2cm,flow_cm3_s_at_1cm,flow_cm3_s_at_1.8cm,sensitivity_s
                0,412.3,405.1,377.9,352.6,0.00021
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: >-
            No curves: the analysis has not succeeded (yet), or it succeeded without an
            answer (status other than `ok`; the detail gives the reason).
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/analyses/{id}/flow-field:
    parameters:
      - $ref: '#/components/parameters/AnalysisId'
    get:
      tags: [analyses]
      operationId: getAnalysisFlowField
      security:
        - bearerAuth: [ctaflow.read]
      summary: The flow field q(t, x)
      description: >-
        The flow at every time sample and every position of the table, of a succeeded
        analysis: `flow_field_cm3_s[k][j]` at `t_s[k]`, `positions_cm[j]`. Served on its own,
        not in the analysis' `result`, because it is most of an area-table result.
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The flow field.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/FlowField'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: >-
            No flow field: the analysis has not succeeded (yet), or it succeeded without an
            answer (the detail gives the reason).
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/analyses/{id}/contours:
    parameters:
      - $ref: '#/components/parameters/AnalysisId'
    get:
      tags: [analyses]
      operationId: getAnalysisContours
      security:
        - bearerAuth: [ctaflow.read]
      summary: A study analysis' contours
      description: >-
        The segmented lumen contour of every followed slice in every phase, in the slice's
        pixel coordinates, of a succeeded study analysis. Served on its own, not in the
        analysis' `result`, because it is most of a study result (about a megabyte).
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The contours.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Contours'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          description: No such analysis, or one made from an area table (it has no images).
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: The analysis has not succeeded (yet).
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/analyses/{id}/report.pdf:
    parameters:
      - $ref: '#/components/parameters/AnalysisId'
    get:
      tags: [reports]
      operationId: getAnalysisReportPdf
      security:
        - bearerAuth: [ctaflow.read]
      summary: The PDF report of a succeeded analysis
      description: >-
        One A4 page (more if the warnings need it): the verdict and its headline, the key
        numbers of each method (pulse wave velocity m/s, alpha cm3/s2, stroke volume ml,
        cardiac output l/min, mean and peak flow ml/s), each marked measured, from prior
        or not identified; the inlet flow plot with its 5-95 % band; the segment; the
        warnings. It names no patient. Any succeeded analysis has one (an area-table
        analysis too). Served as an attachment named `<id>-report.pdf`.
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The PDF report.
          headers:
            Content-Disposition:
              description: '`attachment; filename="<id>-report.pdf"`'
              schema:
                type: string
          content:
            application/pdf:
              schema: {type: string, format: binary}
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: The analysis has not succeeded (yet), or a study analysis' study is no longer stored.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/analyses/{id}/report.dcm:
    parameters:
      - $ref: '#/components/parameters/AnalysisId'
    get:
      tags: [reports]
      operationId: getAnalysisReportSr
      security:
        - bearerAuth: [ctaflow.read]
      summary: The DICOM Comprehensive SR of a succeeded study analysis
      description: >-
        A Comprehensive SR (1.2.840.10008.5.1.4.1.1.88.33, Part 10, explicit VR little
        endian) in the source study (its Study Instance UID, patient and study attributes
        copied from a stored instance) as a new series (number 9901): a measurement report
        in the spirit of TID 1500 (root 126000 DCM "Imaging Measurement Report"; device
        observer; image library of the source images; one measurement group per method with
        NUM items in UCUM units, each with a "Value source" qualifier measured / from prior /
        not identified; the verdict and headline). Its UIDs derive from the analysis id
        (2.25 UUID-derived), so it is the same instance every time. Area-table analyses
        have no source study and answer 404.
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The SR.
          headers:
            Content-Disposition:
              description: '`attachment; filename="<id>-report.dcm"`'
              schema:
                type: string
          content:
            application/dicom:
              schema: {type: string, format: binary}
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: The analysis has not succeeded (yet), or its study is no longer stored.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/analyses/{id}/report-pdf.dcm:
    parameters:
      - $ref: '#/components/parameters/AnalysisId'
    get:
      tags: [reports]
      operationId: getAnalysisReportEncapsulatedPdf
      security:
        - bearerAuth: [ctaflow.read]
      summary: The PDF report as a DICOM Encapsulated PDF of a succeeded study analysis
      description: >-
        Encapsulated PDF Storage (1.2.840.10008.5.1.4.1.1.104.1, modality DOC) in the source
        study as a new series (number 9902), with the same PDF as report.pdf. Area-table
        analyses answer 404.
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The Encapsulated PDF.
          headers:
            Content-Disposition:
              description: '`attachment; filename="<id>-report-pdf.dcm"`'
              schema:
                type: string
          content:
            application/dicom:
              schema: {type: string, format: binary}
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: The analysis has not succeeded (yet), or its study is no longer stored.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/analyses/{id}/deliveries:
    parameters:
      - $ref: '#/components/parameters/AnalysisId'
    get:
      tags: [reports]
      operationId: listAnalysisDeliveries
      security:
        - bearerAuth: [ctaflow.admin]
      summary: The deliveries of an analysis' reports to the configured destinations
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: One delivery per destination (none for area-table analyses or without destinations).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/DeliveryList'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/analyses/{id}/slice.png:
    parameters:
      - $ref: '#/components/parameters/AnalysisId'
    get:
      tags: [analyses]
      operationId: getAnalysisSlice
      security:
        - bearerAuth: [ctaflow.read]
      summary: A study analysis' slice with its segmented contour (PNG)
      parameters:
        - name: phase
          in: query
          required: false
          description: Index of the cardiac phase (default 0).
          schema: {type: integer, minimum: 0, maximum: 18446744073709551615}
        - name: slice
          in: query
          required: false
          description: Index of the slice (default the middle of the segmented ones).
          schema: {type: integer, minimum: 0, maximum: 18446744073709551615}
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The slice (window -200 to 600 HU) with the contour in red.
          content:
            image/png:
              schema: {type: string, format: binary}
        '400':
          $ref: '#/components/responses/BadRequest'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: The analysis has not succeeded, or the study's files are gone.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/analyses/{id}/straightened.png:
    parameters:
      - $ref: '#/components/parameters/AnalysisId'
    get:
      tags: [analyses]
      operationId: getAnalysisStraightened
      security:
        - bearerAuth: [ctaflow.read]
      summary: A study analysis' segment straightened along its centerline, with the measured wall (PNG)
      description: >-
        One phase of the study resampled along the segment's centerline (rows, 0.5 mm apart,
        from the start of the segment) and across it (81 columns, 0.5 mm apart, along the
        image's row direction made perpendicular to the centerline; the centerline in the
        middle column), window -200 to 600 HU. In red on both sides, the wall the measured
        area implies: the centerline ± sqrt(S / pi) at that phase and position.
      parameters:
        - name: phase
          in: query
          required: false
          description: Index of the cardiac phase (default 0).
          schema: {type: integer, minimum: 0, maximum: 18446744073709551615}
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The straightened segment.
          content:
            image/png:
              schema: {type: string, format: binary}
        '400':
          $ref: '#/components/responses/BadRequest'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: The analysis has not succeeded, or the study's files are gone.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/analyses/{id}/plots/{name}.svg:
    parameters:
      - $ref: '#/components/parameters/AnalysisId'
      - name: name
        in: path
        required: true
        description: >-
          `local_flows` (local flow rate at the report fractions over the cycle, the paper's
          Fig. 1), `robust_flow` (the robust inlet flow with its 5-95 % band beside the
          paper's), `phase_picture` (Q(t) with the nullcline branches of A Q² + B Q + C = 0,
          Fig. 2), `sensitivity` (P(t), Fig. 3), `reynolds_womersley` (Reynolds mean and
          peak and Womersley numbers along the segment, Fig. 4), `consistency` (I(alpha)
          over the feasible piece with alpha_opt marked), `areas` (S(t, x) as a heat map).
        schema:
          type: string
          enum: [local_flows, robust_flow, phase_picture, sensitivity, reynolds_womersley, consistency, areas]
    get:
      tags: [analyses]
      operationId: getAnalysisPlot
      security:
        - bearerAuth: [ctaflow.read]
      summary: A figure of the result as SVG
      description: Drawn on request from the stored result, with axes, units and legends.
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The figure.
          content:
            image/svg+xml:
              schema:
                type: string
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          description: No such analysis or no such plot.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: >-
            Nothing to plot: the analysis has not succeeded, or its result has no answer or
            no sensitivity (the detail says why).
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/studies:
    get:
      tags: [studies]
      operationId: listStudies
      security:
        - bearerAuth: [ctaflow.read]
      summary: List stored studies
      description: >-
        Studies, most recently changed first, with instance counts. No patient data but the
        Patient ID (its `links.patient` lists the patient's studies and analyses).
      parameters:
        - name: limit
          in: query
          required: false
          schema: {type: integer, minimum: 1, maximum: 500, default: 50}
        - name: cursor
          in: query
          required: false
          description: >-
            `next_cursor` of the previous page; anything else is refused (400, field
            `cursor`).
          schema: {type: string, pattern: '^[0-9]{1,18}_.+$'}
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: One page of studies.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/StudyList'
        '400':
          $ref: '#/components/responses/BadRequest'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
    post:
      tags: [studies]
      operationId: uploadStudy
      security:
        - bearerAuth: [ctaflow.write]
      summary: Upload DICOM instances (zip, form or one file)
      description: >-
        The body is a zip of DICOM files (`application/zip`), `multipart/form-data` with one or
        more files (each a DICOM file or a zip), or one DICOM file (`application/dicom`). The
        body streams to disk; zips expand one entry at a time, within `--max-zip-entries`,
        `--max-zip-uncompressed-bytes` and `--max-zip-ratio` (an entry over 1 MiB expanding more
        than 200 times its compressed size is refused unread). Each file's declared element
        lengths are checked against the file before it is parsed. An upload slower than
        `--min-upload-bytes-per-second` (1024) over 10 s is cut with 408; a declared
        `Content-Length` over `--max-upload-bytes` is refused with 413 at once. Every file gets a report: `stored`, `duplicate` (the same
        SOP Instance UID with the same bytes: accepted, not stored twice), `conflict` (the same
        UID with different bytes: the stored one is kept), `refused` (with the reason) or
        `skipped` (directories, DICOMDIR, nested zips). Instances stored before a refusal or a
        limit stay stored. Files are named by their SHA-256, never by a name from the request.
      requestBody:
        required: true
        content:
          application/zip:
            schema: {type: string, format: binary}
          multipart/form-data:
            schema:
              type: object
              description: >-
                Files under any field name (the dashboard sends `file`); a part without a file
                name that is neither `application/dicom` nor `application/zip` is a plain field
                and skipped. Field names are printable ASCII without quotes or backslashes.
              propertyNames:
                pattern: '^[ !#-\[\]-~]{1,128}$'
              minProperties: 1
              additionalProperties: {type: string, format: binary}
          application/dicom:
            schema: {type: string, format: binary}
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: At least one instance was stored or already held.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Upload'
        '400':
          $ref: '#/components/responses/BadRequest'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '413':
          $ref: '#/components/responses/TooLarge'
        '415':
          $ref: '#/components/responses/UnsupportedMediaType'
        '422':
          description: >-
            Nothing was accepted: the per-file report says why (application/json); or the zip
            cannot be opened or has too many entries (application/problem+json).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Upload'
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
        '507':
          description: The server cannot write the upload to disk.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/studies/{study_uid}:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
    get:
      tags: [studies]
      operationId: getStudy
      security:
        - bearerAuth: [ctaflow.read]
      summary: A study's summary
      description: >-
        Patient-free but for the Patient ID: the cardiac phases found and how their order was determined, slices per
        phase, pixel and slice spacing, the slice range, the heart rate, and every problem that
        keeps the study from forming a regular phase x slice grid (`complete` is false when one
        of them is blocking).
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The summary.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Study'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
    delete:
      tags: [studies]
      operationId: deleteStudy
      security:
        - bearerAuth: [ctaflow.admin]
      summary: Delete a study (its files and index rows)
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '204':
          description: Deleted.
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/studies/{study_uid}/plan:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
    get:
      tags: [studies, plan]
      operationId: planStudy
      security:
        - bearerAuth: [ctaflow.read]
      summary: What a stored study can give, before it is analysed
      description: >-
        Reads the study's protocol from its DICOM (the phases of the series, Slice Thickness,
        the slices' spacing, Pixel Spacing, the temporal window, the heart rate) and from its
        images (the noise: the spread of the difference between two phases inside round
        contrast-filled vessels, over √2; the lumen's value), and plans it as `POST /v1/plan`
        does, for as much segment as the slices can hold (the stack less 2 cm) and the default
        range of wave speeds. `read_from` says where each value came from. The analysis of the
        study quotes the same plan for the segment it measured (its result's `plan`).
        Decodes two phases: a second or two.
      responses:
        '200':
          description: The protocol as read, and its plan.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/StudyPlan'
        '400':
          $ref: '#/components/responses/BadRequest'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: The study's instances do not form a complete volume.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: >-
            The study does not give a value the planner needs (no heart rate, no vessel in
            which to read the noise, fewer than 6 phases); `field` names it.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          $ref: '#/components/responses/UriTooLong'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/studies/{study_uid}/slice.png:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
    get:
      tags: [studies]
      operationId: getStudySlice
      security:
        - bearerAuth: [ctaflow.read]
      summary: One slice of a stored study (PNG), to review it and place a seed
      description: >-
        The slice as `GET /v1/analyses/{id}/slice.png` shows it, without a contour. With the
        study's `orientation`, `pixel_spacing_mm` and `slice_positions_mm`, a pixel (row r,
        column c) of slice k lies at slice_positions_mm[k] + c × pixel_spacing_mm[1] × row
        direction + r × pixel_spacing_mm[0] × column direction (patient coordinates, mm):
        what `seed_mm` of an analysis takes.
      parameters:
        - name: phase
          in: query
          required: false
          description: Index of the cardiac phase (default 0).
          schema: {type: integer, minimum: 0, maximum: 18446744073709551615}
        - name: slice
          in: query
          required: false
          description: Index of the slice in the phase (default the middle one).
          schema: {type: integer, minimum: 0, maximum: 18446744073709551615}
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The slice (window -200 to 600 HU).
          content:
            image/png:
              schema: {type: string, format: binary}
        '400':
          $ref: '#/components/responses/BadRequest'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: The study's instances do not form a complete volume.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /v1/studies/{study_uid}/analyses:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
    post:
      tags: [studies]
      operationId: analyzeStudy
      security:
        - bearerAuth: [ctaflow.write]
      summary: Segment a study and analyse its flow
      description: >-
        Queues a study analysis on the same queue as `POST /v1/analyses`: the descending aorta is
        segmented in every phase (balloon snake, from `seed_mm` or a seed found automatically),
        its areas are measured perpendicular to the centerline every 1 mm over the segment
        (by default all of the descending aorta the images show, from 1 cm below the arch to
        the first large branch or the end of the stack, at most 40 cm; `segmentation.extent`
        says where and why), and the flow is reconstructed. The
        job reports its stage (loading, segmenting phase k/N, surface, flow); its result adds
        `areas` and `segmentation` to the engine's result. The body is optional.
      requestBody:
        required: false
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/StudyAnalysisRequest'
      parameters:
        - $ref: '#/components/parameters/AllowDuplicate'
      responses:
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: >-
            An identical analysis is already queued or running (and `allow_duplicate` is not
            true): that one, with its URL in `Location`; nothing new is queued.
          headers:
            Location:
              description: The analysis' URL, `/v1/analyses/{id}`.
              schema:
                type: string
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Analysis'
        '202':
          description: Queued.
          headers:
            Location:
              description: The analysis' URL.
              schema: {type: string}
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Analysis'
        '400':
          $ref: '#/components/responses/BadRequest'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          description: The study is not a complete multi-phase series (yet).
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          $ref: '#/components/responses/TooLarge'
        '415':
          $ref: '#/components/responses/UnsupportedMediaType'
        '422':
          description: A field of the request is invalid, or the study has no heart rate and none was given.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /dicomweb/studies:
    get:
      tags: [dicomweb]
      operationId: searchStudies
      security:
        - bearerAuth: [ctaflow.read]
      summary: QIDO-RS study search
      description: >-
        Study-level search (PS3.18 10.6). Every result carries the required study attributes
        (PS3.18 table 10.6.3-3; empty ones as `{"vr": ...}`): Study Date, Study Time, Accession
        Number, Instance Availability, Modalities in Study, Referring Physician's Name, Retrieve
        URL, Patient's Name, Patient ID, Patient's Birth Date, Patient's Sex, Study Instance UID,
        Study ID, Number of Study Related Series and Instances; Study Description and Timezone
        Offset when present. Match keys, by keyword or tag (`PatientID` or `00100020`):
        StudyInstanceUID (a comma-separated list), PatientID, PatientName, PatientBirthDate,
        PatientSex, AccessionNumber, StudyDate, StudyTime, StudyID, StudyDescription,
        ReferringPhysicianName, ModalitiesInStudy (a list; a study matches when any series has
        one). Text values match exactly and case-sensitively, with `*` and `?` wildcards; dates
        and times also as ranges (`20240101-20241231`, `-20241231`, `20240101-`); an empty
        value matches everything and returns the attribute. Any other parameter, a key of a
        lower level, a sequence path or a malformed value is refused 400 naming it. Newest
        study date first; 204 when nothing matches; a `Warning: 299` header when more results
        than `limit` exist, with the offset to ask for.
      parameters:
        - $ref: '#/components/parameters/QidoStudyMatch'
        - $ref: '#/components/parameters/IncludeField'
        - $ref: '#/components/parameters/FuzzyMatching'
        - $ref: '#/components/parameters/Limit'
        - $ref: '#/components/parameters/Offset'
      responses: &qido_responses
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: Matching resources, in the DICOM JSON model.
          headers:
            Warning:
              description: >-
                `299 ctaflow "..."` when more results exist beyond `limit`, and one per
                ignored `includefield` name.
              schema: {type: string}
          content:
            application/dicom+json:
              schema:
                type: array
                items:
                  $ref: '#/components/schemas/DicomJsonDataset'
        '204':
          description: Nothing matches.
          headers:
            Warning:
              description: '`299 ctaflow "..."` per ignored `includefield` name.'
              schema: {type: string}
        '400':
          $ref: '#/components/responses/BadRequest'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '406':
          $ref: '#/components/responses/NotAcceptable'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
    post:
      tags: [dicomweb]
      operationId: storeInstances
      security:
        - bearerAuth: [ctaflow.write]
      summary: STOW-RS store instances
      description: >-
        PS3.18 10.5: `multipart/related; type="application/dicom"` (the `type` parameter may be
        left out), one DICOM file per part, read part by part from the stream and spooled to
        disk (memory does not grow with the request, whatever its framing). Boundaries of up to
        256 characters are accepted (RFC 2046 allows 70; Orthanc sends 73). A part declared
        `application/dicom`, `application/octet-stream` or without a Content-Type is stored
        when it is a DICOM Part 10 file; a part of another type is refused. The response lists
        stored instances (and ones already held with the same bytes) in the Referenced SOP
        Sequence (0008,1199), each with its Retrieve URL (0008,1190), and the study's Retrieve
        URL when all belong to one study; refused ones go in the Failed SOP Sequence
        (0008,1198) with a Failure Reason (0008,1197): C000 cannot understand (not DICOM,
        truncated, a required tag missing, a part of another type), C122 transfer syntax not
        supported, 0111 the SOP Instance UID is already stored with different content (the
        stored one is kept), A900 the instance is not of the study in the URL, A700 out of
        resources. Each failed item also carries the reason as text in the private attribute
        (0009,1001) LT of creator (0009,0010) `CTAFLOW`, and the first reason is repeated in a
        `Warning: 299` header. 200 when every instance was stored, 202 when some failed, 409
        when all failed. A body whose framing is broken is answered 400 naming what is wrong and
        in which part (the instances before it stay stored). A request of more than
        `--max-stow-parts` parts (100,000) is answered 413 at the first part over it (the
        instances before it stay stored, named). Of the refused parts the first 100 are listed
        in the Failed SOP Sequence; the others are counted in the `Warning` header
        ("N more parts refused, not listed").
      requestBody:
        required: true
        content:
          multipart/related:
            schema: {type: string, format: binary}
      responses: &stow_responses
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          $ref: '#/components/responses/StoreResponse'
        '202':
          $ref: '#/components/responses/StoreResponse'
        '400':
          $ref: '#/components/responses/BadRequest'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '406':
          $ref: '#/components/responses/NotAcceptable'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '409':
          $ref: '#/components/responses/StoreResponse'
        '413':
          $ref: '#/components/responses/TooLarge'
        '415':
          $ref: '#/components/responses/UnsupportedMediaType'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
        '507':
          description: The server cannot write the upload to disk.
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /dicomweb/studies/{study_uid}:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
    get:
      tags: [dicomweb]
      operationId: retrieveStudy
      security:
        - bearerAuth: [ctaflow.read]
      summary: WADO-RS retrieve a study
      description: &retrieve_description >-
        PS3.18 10.4: the instances as `multipart/related; type="application/dicom"`, each part
        the stored file streamed as it was received (nothing is held in memory), with its
        `transfer-syntax` and `Content-Location` (the instance's URL). `Accept` may be absent,
        `*/*`, or `multipart/related; type="application/dicom"` with `transfer-syntax=*` or the
        stored transfer syntax; no transcoding is done, so another transfer syntax, or another
        media type (bulk data, zip, rendered), is answered 406 saying what is stored.
      responses: &retrieve_responses
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: The instances, one per part.
          content:
            multipart/related:
              schema: {type: string, format: binary}
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '406':
          $ref: '#/components/responses/NotAcceptable'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
    post:
      tags: [dicomweb]
      operationId: storeStudyInstances
      security:
        - bearerAuth: [ctaflow.write]
      summary: STOW-RS store instances of one study
      description: >-
        As `POST /dicomweb/studies`; an instance of another study is refused with Failure
        Reason A900.
      requestBody:
        required: true
        content:
          multipart/related:
            schema: {type: string, format: binary}
      responses: *stow_responses
  /dicomweb/studies/{study_uid}/metadata:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
    get:
      tags: [dicomweb]
      operationId: retrieveStudyMetadata
      security:
        - bearerAuth: [ctaflow.read]
      summary: WADO-RS metadata of a study
      description: &metadata_description >-
        PS3.18 10.4: an array with each instance's header in the DICOM JSON model, without bulk
        data: Pixel Data is left out, as are other binary values over 4 KiB; smaller binary
        values are inline (`InlineBinary`). Served as application/dicom+json only (406 for
        XML).
      responses: &metadata_responses
        '414':
          $ref: '#/components/responses/UriTooLong'
        '200':
          description: One data set per instance.
          content:
            application/dicom+json:
              schema:
                type: array
                items:
                  $ref: '#/components/schemas/DicomJsonDataset'
        '401':
          $ref: '#/components/responses/Unauthorized'
        '403':
          $ref: '#/components/responses/Forbidden'
        '404':
          $ref: '#/components/responses/NotFound'
        '406':
          $ref: '#/components/responses/NotAcceptable'
        '408':
          $ref: '#/components/responses/RequestTimeout'
        '500':
          $ref: '#/components/responses/InternalError'
        '503':
          $ref: '#/components/responses/StoreUnavailable'
  /dicomweb/studies/{study_uid}/series:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
    get:
      tags: [dicomweb]
      operationId: searchStudySeries
      security:
        - bearerAuth: [ctaflow.read]
      summary: QIDO-RS series of a study
      description: &series_description >-
        Series-level search (PS3.18 10.6). Every result carries the required series attributes
        (PS3.18 table 10.6.3-4): Modality, Series Description, Retrieve URL, Series Instance
        UID, Series Number, Number of Series Related Instances, Performed Procedure Step Start
        Date and Time (Request Attribute Sequence and Timezone Offset when present), and the
        Study Instance UID; across studies (`/dicomweb/series`) also the study attributes.
        Match keys: the study-level ones (see `GET /dicomweb/studies`; ModalitiesInStudy too)
        and SeriesInstanceUID (a list), Modality (a list), SeriesNumber, SeriesDescription.
        Ordered by study, then Series Number.
      parameters:
        - $ref: '#/components/parameters/QidoSeriesMatch'
        - $ref: '#/components/parameters/IncludeField'
        - $ref: '#/components/parameters/FuzzyMatching'
        - $ref: '#/components/parameters/Limit'
        - $ref: '#/components/parameters/Offset'
      responses: *qido_responses
  /dicomweb/series:
    get:
      tags: [dicomweb]
      operationId: searchSeries
      security:
        - bearerAuth: [ctaflow.read]
      summary: QIDO-RS series search across studies
      description: *series_description
      parameters:
        - $ref: '#/components/parameters/QidoSeriesMatch'
        - $ref: '#/components/parameters/IncludeField'
        - $ref: '#/components/parameters/FuzzyMatching'
        - $ref: '#/components/parameters/Limit'
        - $ref: '#/components/parameters/Offset'
      responses: *qido_responses
  /dicomweb/studies/{study_uid}/instances:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
    get:
      tags: [dicomweb]
      operationId: searchStudyInstances
      security:
        - bearerAuth: [ctaflow.read]
      summary: QIDO-RS instances of a study
      description: &instances_description >-
        Instance-level search (PS3.18 10.6). Every result carries the required instance
        attributes (PS3.18 table 10.6.3-5): SOP Class UID, SOP Instance UID, Instance
        Availability, Retrieve URL, Instance Number, Rows, Columns, Bits Allocated, Number of
        Frames (Timezone Offset when present), with the Study and Series Instance UIDs; the
        series attributes when the URL names no series, the study attributes when it names no
        study. Match keys: those of the study and series levels and SOPInstanceUID (a list),
        SOPClassUID (a list), InstanceNumber. `includefield=all` returns each instance's
        whole header (without bulk data).
      parameters:
        - $ref: '#/components/parameters/QidoInstanceMatch'
        - $ref: '#/components/parameters/IncludeField'
        - $ref: '#/components/parameters/FuzzyMatching'
        - $ref: '#/components/parameters/Limit'
        - $ref: '#/components/parameters/Offset'
      responses: *qido_responses
  /dicomweb/instances:
    get:
      tags: [dicomweb]
      operationId: searchInstances
      security:
        - bearerAuth: [ctaflow.read]
      summary: QIDO-RS instance search across studies
      description: *instances_description
      parameters:
        - $ref: '#/components/parameters/QidoInstanceMatch'
        - $ref: '#/components/parameters/IncludeField'
        - $ref: '#/components/parameters/FuzzyMatching'
        - $ref: '#/components/parameters/Limit'
        - $ref: '#/components/parameters/Offset'
      responses: *qido_responses
  /dicomweb/studies/{study_uid}/series/{series_uid}:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
      - $ref: '#/components/parameters/SeriesUid'
    get:
      tags: [dicomweb]
      operationId: retrieveSeries
      security:
        - bearerAuth: [ctaflow.read]
      summary: WADO-RS retrieve a series
      description: *retrieve_description
      responses: *retrieve_responses
  /dicomweb/studies/{study_uid}/series/{series_uid}/metadata:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
      - $ref: '#/components/parameters/SeriesUid'
    get:
      tags: [dicomweb]
      operationId: retrieveSeriesMetadata
      security:
        - bearerAuth: [ctaflow.read]
      summary: WADO-RS metadata of a series
      description: *metadata_description
      responses: *metadata_responses
  /dicomweb/studies/{study_uid}/series/{series_uid}/instances:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
      - $ref: '#/components/parameters/SeriesUid'
    get:
      tags: [dicomweb]
      operationId: searchSeriesInstances
      security:
        - bearerAuth: [ctaflow.read]
      summary: QIDO-RS instances of a series
      description: *instances_description
      parameters:
        - $ref: '#/components/parameters/QidoInstanceMatch'
        - $ref: '#/components/parameters/IncludeField'
        - $ref: '#/components/parameters/FuzzyMatching'
        - $ref: '#/components/parameters/Limit'
        - $ref: '#/components/parameters/Offset'
      responses: *qido_responses
  /dicomweb/studies/{study_uid}/series/{series_uid}/instances/{sop_instance_uid}:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
      - $ref: '#/components/parameters/SeriesUid'
      - $ref: '#/components/parameters/SopInstanceUid'
    get:
      tags: [dicomweb]
      operationId: retrieveInstance
      security:
        - bearerAuth: [ctaflow.read]
      summary: WADO-RS retrieve an instance
      description: *retrieve_description
      responses: *retrieve_responses
  /dicomweb/studies/{study_uid}/series/{series_uid}/instances/{sop_instance_uid}/metadata:
    parameters:
      - $ref: '#/components/parameters/StudyUid'
      - $ref: '#/components/parameters/SeriesUid'
      - $ref: '#/components/parameters/SopInstanceUid'
    get:
      tags: [dicomweb]
      operationId: retrieveInstanceMetadata
      security:
        - bearerAuth: [ctaflow.read]
      summary: WADO-RS metadata of an instance
      description: *metadata_description
      responses: *metadata_responses
components:
  securitySchemes:
    bearerAuth:
      type: http
      scheme: bearer
      description: >-
        An API token from `--api-tokens` / `CTAFLOW_API_TOKENS` or the token file, or a JWT
        from the OpenID Connect provider of `--jwt-issuer`, sent as
        `Authorization: Bearer <token>`. Each operation's `security` names the role it needs:
        `ctaflow.read` (read studies, analyses, reports, images), `ctaflow.write` (upload,
        analyse, cancel) or `ctaflow.admin` (delete, deliveries, metrics). A JWT carries roles
        in its `scope` (space-separated) or `roles` claim; a token file line `TOKEN read,write`
        names a static token's roles (a line without roles holds all three). A valid token
        without the role is answered 403. When the server has no tokens configured it listens
        on loopback only and does not check them.
  parameters:
    AnalysisId:
      name: id
      in: path
      required: true
      description: The analysis id (a UUIDv7, as returned by POST /v1/analyses).
      schema:
        type: string
      example: 0197a3c2-6d1e-7b8a-9f10-2c3d4e5f6a7b
    AllowDuplicate:
      name: allow_duplicate
      in: query
      required: false
      description: >-
        Queue a new analysis even when an identical one (same kind and the same input
        after defaults are filled in) is queued or running. False (the default): that one
        is returned with 200 instead.
      schema:
        type: boolean
        default: false
    StudyUid:
      name: study_uid
      in: path
      required: true
      description: The Study Instance UID (0020,000D).
      schema:
        type: string
        pattern: '^[0-9.]{1,64}$'
      example: 2.25.123456789
    SeriesUid:
      name: series_uid
      in: path
      required: true
      description: The Series Instance UID (0020,000E).
      schema:
        type: string
        pattern: '^[0-9.]{1,64}$'
    SopInstanceUid:
      name: sop_instance_uid
      in: path
      required: true
      description: The SOP Instance UID (0008,0018).
      schema:
        type: string
        pattern: '^[0-9.]{1,64}$'
    QidoStudyMatch:
      name: match keys
      in: query
      required: false
      description: >-
        Attribute matching, `{keyword}={value}`, e.g. `PatientID=123`, `PatientName=Doe*`,
        `StudyDate=20240101-20241231`, `ModalitiesInStudy=CT,MR`: the keys a study-level search
        supports, each at most once (a key may also be given by its tag, `ggggeeee`). An empty
        value returns the attribute without filtering. Any other key, or a value outside its
        pattern, is refused 400 naming it.
      style: form
      explode: true
      schema:
        $ref: '#/components/schemas/QidoStudyKeys'
    QidoSeriesMatch:
      name: match keys
      in: query
      required: false
      description: >-
        Attribute matching, `{keyword}={value}`, e.g. `PatientID=123`, `PatientName=Doe*`,
        `StudyDate=20240101-20241231`, `ModalitiesInStudy=CT,MR`: the keys a series-level search
        supports, each at most once (a key may also be given by its tag, `ggggeeee`). An empty
        value returns the attribute without filtering. Any other key, or a value outside its
        pattern, is refused 400 naming it.
      style: form
      explode: true
      schema:
        $ref: '#/components/schemas/QidoSeriesKeys'
    QidoInstanceMatch:
      name: match keys
      in: query
      required: false
      description: >-
        Attribute matching, `{keyword}={value}`, e.g. `PatientID=123`, `PatientName=Doe*`,
        `StudyDate=20240101-20241231`, `ModalitiesInStudy=CT,MR`: the keys a instance-level search
        supports, each at most once (a key may also be given by its tag, `ggggeeee`). An empty
        value returns the attribute without filtering. Any other key, or a value outside its
        pattern, is refused 400 naming it.
      style: form
      explode: true
      schema:
        $ref: '#/components/schemas/QidoInstanceKeys'
    IncludeField:
      name: includefield
      in: query
      required: false
      description: >-
        More attributes to return, by keyword or tag, comma-separated or repeated, taken from
        the stored header when it has them; `all` returns every supported attribute of the
        level (at the instance level, the whole header without bulk data). A name that is
        not a DICOM attribute, or one inside a sequence (`a.b`), is ignored and named in a
        `Warning: 299` header.
      schema: {type: string}
    FuzzyMatching:
      name: fuzzymatching
      in: query
      required: false
      description: >-
        `true`: person names (PatientName, ReferringPhysicianName) match case-insensitively
        at the start of any name component (`jane` matches `Doe^Jane`). Default `false`.
      schema: {type: boolean, default: false}
    Limit:
      name: limit
      in: query
      required: false
      description: At most this many results (1 to 1000; outside that range 400).
      schema: {type: integer, minimum: 1, maximum: 1000, default: 100}
    Offset:
      name: offset
      in: query
      required: false
      description: Skip this many results (0 to 2147483647; outside that range 400).
      schema: {type: integer, minimum: 0, maximum: 2147483647, default: 0}
  responses:
    NotAcceptable:
      description: The server cannot produce a representation the Accept header allows.
      content:
        application/problem+json:
          schema:
            $ref: '#/components/schemas/Problem'
    BadRequest:
      description: A malformed request (query, body or multipart framing).
      content:
        application/problem+json:
          schema:
            $ref: '#/components/schemas/Problem'
    TooLarge:
      description: >-
        The upload exceeds `--max-upload-bytes` (8 GiB by default): at once when its
        `Content-Length` declares more, otherwise when the limit is reached, with the instances
        read before it stored; or, in STOW-RS, more than `--max-stow-parts` parts.
      content:
        application/problem+json:
          schema:
            $ref: '#/components/schemas/Problem'
    UnsupportedMediaType:
      description: The body's content type is not one this route takes.
      content:
        application/problem+json:
          schema:
            $ref: '#/components/schemas/Problem'
    StoreResponse:
      description: The Store Instances Response Module (PS3.18 table 10.5.3-2).
      content:
        application/dicom+json:
          schema:
            $ref: '#/components/schemas/StoreInstancesResponse'
    Forbidden:
      description: >-
        The token is valid but lacks the role the operation needs; the `detail` names it
        (`ctaflow.read`, `ctaflow.write` or `ctaflow.admin`).
      content:
        application/problem+json:
          schema:
            $ref: '#/components/schemas/Problem'
    Unauthorized:
      description: No bearer token, or a token that is not valid.
      headers:
        WWW-Authenticate:
          description: '`Bearer`'
          schema:
            type: string
            const: Bearer
      content:
        application/problem+json:
          schema:
            $ref: '#/components/schemas/Problem'
    NotFound:
      description: No analysis (or study) with this id.
      content:
        application/problem+json:
          schema:
            $ref: '#/components/schemas/Problem'
    StoreUnavailable:
      description: The database is not available.
      content:
        application/problem+json:
          schema:
            $ref: '#/components/schemas/Problem'
    InternalError:
      description: An internal error (see the server log).
      content:
        application/problem+json:
          schema:
            $ref: '#/components/schemas/Problem'
    UriTooLong:
      description: >-
        The request target (path and query) is over 16 KiB; hyper itself refuses targets over
        64 KiB with a bare 414.
      content:
        application/problem+json:
          schema:
            $ref: '#/components/schemas/Problem'
    RequestTimeout:
      description: >-
        The request took longer than the configured timeout (30 s by default; uploads 3600 s),
        or an upload arrived slower than `--min-upload-bytes-per-second` over 10 s.
      content:
        application/problem+json:
          schema:
            $ref: '#/components/schemas/Problem'
  schemas:
    Protocol:
      type: object
      description: A CT protocol to plan (`ctaflow plan`'s flags, snake_case).
      additionalProperties: false
      required: [length_cm, phases, temporal_window_s, noise_hu]
      properties:
        length_cm:
          type: number
          minimum: 2
          maximum: 40
          description: Segment of descending aorta covered, cm.
        phases:
          type: integer
          minimum: 6
          maximum: 100
          description: Cardiac phases reconstructed over the R-R interval.
        temporal_window_s:
          type: number
          minimum: 0
          maximum: 0.5
          description: >-
            The scanner's temporal window (full width at half maximum), s; less than half the
            cardiac cycle.
        slice_thickness_mm:
          type: number
          minimum: 0.25
          maximum: 10
          default: 1
        slice_spacing_mm:
          type: number
          minimum: 0.25
          maximum: 10
          default: 1
        pixel_mm:
          type: number
          minimum: 0.1
          maximum: 3
          default: 0.7
        noise_hu:
          type: number
          minimum: 0
          maximum: 500
          description: Image noise in the aorta (standard deviation per pixel), HU.
        heart_rate_bpm:
          type: number
          minimum: 30
          maximum: 200
          default: 60
        wave_speed_m_s:
          description: One wave speed, or a range [low, high] planned at five speeds across it.
          default: [4, 12]
          oneOf:
            - type: number
              minimum: 1
              maximum: 50
            - type: array
              items:
                type: number
                minimum: 1
                maximum: 50
              minItems: 2
              maxItems: 2
        lumen_hu:
          type: number
          minimum: 100
          maximum: 1500
          default: 350
          description: Contrast in the lumen, HU.
    PlanAtWaveSpeed:
      type: object
      required: [wave_speed_m_s, wave_speed_sd, pulsatile_flow_sd, probability_measured]
      properties:
        wave_speed_m_s:
          type: number
        wave_speed_sd:
          type: number
          description: Expected standard deviation of the measured wave speed, over it.
        pulsatile_flow_sd:
          type: number
          description: >-
            Expected standard deviation of the pulsatile inlet flow over its RMS: the wave
            speed's share (the flow of a wave scales with its speed).
        probability_measured:
          type: number
          minimum: 0
          maximum: 1
    PlanAtLength:
      type: object
      description: >-
        What the protocol would give over another segment length, at the wave speed it serves
        worst.
      required: [length_cm, wave_speed_sd, probability_measured]
      properties:
        length_cm:
          type: number
        wave_speed_sd:
          type: number
          description: Expected standard deviation of the measured wave speed, over it.
        probability_measured:
          type: number
          minimum: 0
          maximum: 1
    StudyPlan:
      type: object
      description: A stored study's protocol as read from its DICOM and images, and its plan.
      required: [read_from, coverage_cm, plan]
      properties:
        read_from:
          type: object
          description: Where each value of `plan.protocol` came from, in words (keys as the protocol's).
          additionalProperties: {type: string}
        coverage_cm:
          type: number
          minimum: 0
          description: Length the slices cover along their normal, cm.
        plan:
          $ref: '#/components/schemas/Plan'
    StudyPlanUnavailable:
      type: object
      description: Why an analysis quotes no plan (e.g. no vessel in which to read the noise).
      required: [unavailable]
      properties:
        unavailable: {type: string}
    Plan:
      type: object
      required: [protocol, vessel, errors, resolved_harmonics, floor, at_wave_speed, by_length,
        wave_speed_sd, pulsatile_flow_sd, probability_measured, shortest_segment_cm,
        fewest_phases, best_change, efficiency, summary]
      properties:
        protocol:
          $ref: '#/components/schemas/Protocol'
        vessel:
          type: object
          description: The model vessel the figures are for.
          required: [mean_area_cm2, mean_flow_cm3_s, reflection, outlet_beyond, psf_sigma_mm, wall_hu]
          properties:
            mean_area_cm2: {type: number}
            mean_flow_cm3_s: {type: number}
            reflection: {type: number}
            outlet_beyond:
              type: number
              description: The reflecting outlet's distance beyond the segment over its length.
            psf_sigma_mm: {type: number}
            wall_hu: {type: number}
        errors:
          type: object
          description: The area errors the study's table will state.
          required: [slice_sd_cm2, area_error_sd_cm2, error_correlation_mm]
          properties:
            slice_sd_cm2:
              type: number
              description: One phase's area error on one slice, cm².
            area_error_sd_cm2:
              type: number
              description: Per table position after the wall smoother, cm².
            error_correlation_mm:
              type: number
        resolved_harmonics:
          type: integer
          description: Harmonics the phases resolve and the window passes.
        floor:
          type: number
          description: >-
            F: the share of the pulsatile inflow (RMS) above the resolved harmonics, which no
            analysis of this protocol can hold.
        at_wave_speed:
          type: array
          items:
            $ref: '#/components/schemas/PlanAtWaveSpeed'
        by_length:
          type: array
          description: >-
            The same protocol over segment lengths of 5-40 cm and its own, at the wave speed it
            serves worst (the dashboard's SD-against-length plot).
          items:
            $ref: '#/components/schemas/PlanAtLength'
        wave_speed_sd:
          type: number
          description: The worst over the wave speeds planned for.
        pulsatile_flow_sd:
          type: number
        probability_measured:
          type: number
          minimum: 0
          maximum: 1
        shortest_segment_cm:
          type: [number, 'null']
          description: >-
            The shortest segment (whole cm) at which the worst wave speed is measured with
            probability 90 %, the rest unchanged; null when none up to 40 cm.
        fewest_phases:
          type: [integer, 'null']
          description: The fewest phases that reach it; null when none up to 40.
        best_change:
          description: The single change that lowers the worst SD most (null when none does).
          oneOf:
            - type: 'null'
            - type: object
              required: [field, from, to, description, wave_speed_sd_before, wave_speed_sd_after,
                probability_measured_after]
              properties:
                field:
                  type: string
                  enum: [phases, length_cm, noise_hu, temporal_window_s, slice_mm]
                from: {type: number}
                to: {type: number}
                description:
                  type: string
                  description: In words, e.g. "20 phases instead of 10".
                wave_speed_sd_before: {type: number}
                wave_speed_sd_after: {type: number}
                probability_measured_after: {type: number}
        efficiency:
          type: number
          description: The measured efficiency the bound is scaled by (SD over the bound).
        summary:
          type: string
          description: The plan in words.
    QidoUidValue:
      type: string
      description: A UID or a list of UIDs separated by `,` or `\` (no wildcards).
      pattern: '^([0-9.]{1,64}([,\\][0-9.]{1,64})*)?$'
    QidoTextValue:
      type: string
      description: A value, with `*` and `?` as wildcards; at most 256 characters.
      maxLength: 256
    QidoDateValue:
      type: string
      description: A date `YYYYMMDD`, or a range `YYYYMMDD-YYYYMMDD`, `-YYYYMMDD`, `YYYYMMDD-`.
      pattern: '^([0-9]{8}|[0-9]{8}-|-[0-9]{8}|[0-9]{8}-[0-9]{8})?$'
    QidoTimeValue:
      type: string
      description: A time `HH`, `HHMM`, `HHMMSS` or `HHMMSS.FFFFFF`, or a range of two (either end may be left open).
      pattern: '^(([0-9]{2}|[0-9]{4}|[0-9]{6}(\.[0-9]{1,6})?)|([0-9]{2}|[0-9]{4}|[0-9]{6}(\.[0-9]{1,6})?)-|-([0-9]{2}|[0-9]{4}|[0-9]{6}(\.[0-9]{1,6})?)|([0-9]{2}|[0-9]{4}|[0-9]{6}(\.[0-9]{1,6})?)-([0-9]{2}|[0-9]{4}|[0-9]{6}(\.[0-9]{1,6})?))?$'
    QidoIntValue:
      type: string
      description: An integer (IS), at most 12 characters.
      pattern: '^([+-]?[0-9]{1,11})?$'
    QidoCodeValue:
      type: string
      description: A code or a list of codes separated by `,` or `\`.
      pattern: '^([^,\\]+([,\\][^,\\]+)*)?$'
    QidoStudyKeys:
      type: object
      additionalProperties: false
      properties:
        StudyInstanceUID: {$ref: '#/components/schemas/QidoUidValue'}
        PatientID: {$ref: '#/components/schemas/QidoTextValue'}
        PatientName: {$ref: '#/components/schemas/QidoTextValue'}
        PatientBirthDate: {$ref: '#/components/schemas/QidoDateValue'}
        PatientSex: {$ref: '#/components/schemas/QidoCodeValue'}
        AccessionNumber: {$ref: '#/components/schemas/QidoTextValue'}
        StudyDate: {$ref: '#/components/schemas/QidoDateValue'}
        StudyTime: {$ref: '#/components/schemas/QidoTimeValue'}
        StudyID: {$ref: '#/components/schemas/QidoTextValue'}
        StudyDescription: {$ref: '#/components/schemas/QidoTextValue'}
        ReferringPhysicianName: {$ref: '#/components/schemas/QidoTextValue'}
        ModalitiesInStudy: {$ref: '#/components/schemas/QidoCodeValue'}
    QidoSeriesKeys:
      type: object
      additionalProperties: false
      properties:
        StudyInstanceUID: {$ref: '#/components/schemas/QidoUidValue'}
        PatientID: {$ref: '#/components/schemas/QidoTextValue'}
        PatientName: {$ref: '#/components/schemas/QidoTextValue'}
        PatientBirthDate: {$ref: '#/components/schemas/QidoDateValue'}
        PatientSex: {$ref: '#/components/schemas/QidoCodeValue'}
        AccessionNumber: {$ref: '#/components/schemas/QidoTextValue'}
        StudyDate: {$ref: '#/components/schemas/QidoDateValue'}
        StudyTime: {$ref: '#/components/schemas/QidoTimeValue'}
        StudyID: {$ref: '#/components/schemas/QidoTextValue'}
        StudyDescription: {$ref: '#/components/schemas/QidoTextValue'}
        ReferringPhysicianName: {$ref: '#/components/schemas/QidoTextValue'}
        ModalitiesInStudy: {$ref: '#/components/schemas/QidoCodeValue'}
        SeriesInstanceUID: {$ref: '#/components/schemas/QidoUidValue'}
        Modality: {$ref: '#/components/schemas/QidoCodeValue'}
        SeriesNumber: {$ref: '#/components/schemas/QidoIntValue'}
        SeriesDescription: {$ref: '#/components/schemas/QidoTextValue'}
    QidoInstanceKeys:
      type: object
      additionalProperties: false
      properties:
        StudyInstanceUID: {$ref: '#/components/schemas/QidoUidValue'}
        PatientID: {$ref: '#/components/schemas/QidoTextValue'}
        PatientName: {$ref: '#/components/schemas/QidoTextValue'}
        PatientBirthDate: {$ref: '#/components/schemas/QidoDateValue'}
        PatientSex: {$ref: '#/components/schemas/QidoCodeValue'}
        AccessionNumber: {$ref: '#/components/schemas/QidoTextValue'}
        StudyDate: {$ref: '#/components/schemas/QidoDateValue'}
        StudyTime: {$ref: '#/components/schemas/QidoTimeValue'}
        StudyID: {$ref: '#/components/schemas/QidoTextValue'}
        StudyDescription: {$ref: '#/components/schemas/QidoTextValue'}
        ReferringPhysicianName: {$ref: '#/components/schemas/QidoTextValue'}
        ModalitiesInStudy: {$ref: '#/components/schemas/QidoCodeValue'}
        SeriesInstanceUID: {$ref: '#/components/schemas/QidoUidValue'}
        Modality: {$ref: '#/components/schemas/QidoCodeValue'}
        SeriesNumber: {$ref: '#/components/schemas/QidoIntValue'}
        SeriesDescription: {$ref: '#/components/schemas/QidoTextValue'}
        SOPInstanceUID: {$ref: '#/components/schemas/QidoUidValue'}
        SOPClassUID: {$ref: '#/components/schemas/QidoUidValue'}
        InstanceNumber: {$ref: '#/components/schemas/QidoIntValue'}
    DicomJsonDataset:
      type: object
      description: A data set in the DICOM JSON model (PS3.18 F.2), keyed by tag.
      propertyNames:
        pattern: '^[0-9A-F]{8}$'
      additionalProperties:
        type: object
        required: [vr]
        properties:
          vr: {type: string, pattern: '^[A-Z]{2}$'}
          Value: {type: array}
    StoreInstancesResponse:
      type: object
      additionalProperties: false
      properties:
        '00081190':
          type: object
          description: Retrieve URL of the study, when every stored instance belongs to one study.
          required: [vr, Value]
          properties:
            vr: {const: UR}
            Value:
              type: array
              items: {type: string, format: uri}
        '00081199':
          type: object
          description: Referenced SOP Sequence (stored or already held).
          required: [vr, Value]
          properties:
            vr: {const: SQ}
            Value:
              type: array
              items: {$ref: '#/components/schemas/DicomJsonDataset'}
        '00081198':
          type: object
          description: Failed SOP Sequence, each item with a Failure Reason (0008,1197).
          required: [vr, Value]
          properties:
            vr: {const: SQ}
            Value:
              type: array
              items:
                allOf:
                  - $ref: '#/components/schemas/DicomJsonDataset'
                  - required: ['00081197']
    FileReport:
      type: object
      additionalProperties: false
      required: [status]
      properties:
        name:
          type: string
          description: The file's name in the zip or form (a label only).
        status:
          type: string
          enum: [stored, duplicate, conflict, replaced, refused, skipped]
        sop_instance_uid: {type: string}
        sop_class_uid: {type: string}
        study_uid: {type: string}
        reason:
          type: string
          description: Why the file was refused, skipped or is in conflict.
    Upload:
      type: object
      additionalProperties: false
      required: [stored, duplicates, conflicts, refused, skipped, studies, files]
      properties:
        stored: {type: integer, minimum: 0}
        duplicates: {type: integer, minimum: 0}
        conflicts: {type: integer, minimum: 0}
        refused: {type: integer, minimum: 0}
        skipped: {type: integer, minimum: 0}
        studies:
          type: array
          description: Summaries of the studies the accepted instances belong to.
          items: {$ref: '#/components/schemas/Study'}
        files:
          type: array
          items: {$ref: '#/components/schemas/FileReport'}
    StudyLinks:
      type: object
      additionalProperties: false
      required: [self]
      properties:
        self: {type: string}
        patient:
          type: string
          description: The patient's studies and analyses (`/v1/patients/{patient_id}/analyses`), when the study has a Patient ID.
    LayoutProblem:
      type: object
      additionalProperties: false
      required: [code, detail, blocking]
      properties:
        code:
          type: string
          enum: [no_images, no_phase_order, orientation, grid, frame_of_reference, slice_positions, gap, duplicate_slice, uneven_spacing, no_heart_rate]
        detail: {type: string}
        blocking:
          type: boolean
          description: A blocking problem keeps the volume from being assembled.
    Study:
      type: object
      additionalProperties: false
      description: A stored study, summarised without patient data but its Patient ID.
      required: [study_uid, created_at, updated_at, instances, series, size_bytes, modalities, description,
        study_date, patient_id, complete, completeness, arriving, phase_source, phases, slices_per_phase, rows, columns, pixel_spacing_mm, orientation,
        slice_positions_mm, slice_spacing_mm, z_range_mm, heart_rate_bpm, heart_rate_source, problems, unused_instances, links]
      properties:
        study_uid: {type: string}
        created_at: {type: string, format: date-time}
        updated_at:
          type: string
          format: date-time
          description: When an instance was last added.
        instances: {type: integer}
        series: {type: integer}
        size_bytes: {type: integer}
        modalities:
          type: array
          items: {type: string}
        description:
          type: [string, 'null']
          description: The Study Description (0008,1030) of its instances.
        study_date:
          type: [string, 'null']
          format: date
          description: The Study Date (0008,0020) of its instances.
        patient_id:
          type: [string, 'null']
          description: >-
            The Patient ID (0010,0020) of its instances, the one patient attribute `/v1` serves
            (to group a patient's studies); null when they carry none.
        complete:
          type: boolean
          description: >-
            True when the instances form a regular phase x slice grid (no blocking problem),
            the counts the files declare are met (`completeness.state` is not `incomplete`) and
            no transfer is still bringing instances (`arriving` is false).
        completeness:
          type: object
          additionalProperties: false
          required: [state, expected_instances, received, source]
          description: Whether every instance the files announce has arrived.
          properties:
            state:
              enum: [complete, incomplete, undeclared]
              description: >-
                `complete`: the declared counts are met; `incomplete`: not (yet), so the study is
                not analysed; `undeclared`: the files declare no count, so only the grid and the
                quiet period before an automatic analysis tell (which then logs a warning).
            expected_instances:
              type: [integer, 'null']
              description: Declared phases x the most slices any phase has.
            received:
              type: integer
              description: Instances of the volume (phases x slices) received.
            source:
              enum: [number_of_temporal_positions, cardiac_number_of_images, null]
              description: >-
                The attribute that declared the number of phases: Number of Temporal Positions
                (0020,0105), else Cardiac Number of Images (0018,1090).
        arriving:
          type: boolean
          description: >-
            An upload, STOW-RS request or DIMSE association under way on this server, or on
            another server sharing its database, is still bringing instances of the study: until
            it ends the study is not complete (half of a zip's phases form a regular grid too), an
            analysis of it is refused with 409 and the quiet period does not start one. Another
            server's transfer is seen through a stamp it renews every 2 s; a stamp left by a server
            that stopped expires after 10 s.
        phase_source:
          description: >-
            How the cardiac phases were ordered: Nominal Percentage of Cardiac Phase (0020,9241),
            Trigger Time (0018,1060) over the R-R interval, a percentage in the Series
            Description, or a single phase (no phase information, one stack).
          enum: [nominal_percentage, trigger_time, series_description, single_phase, null]
        phases:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [percent, slices]
            properties:
              percent:
                type: number
                description: Cardiac phase, percent of R-R.
              slices: {type: integer}
        slices_per_phase: {type: integer}
        rows: {type: [integer, 'null']}
        columns: {type: [integer, 'null']}
        pixel_spacing_mm:
          description: Between rows, between columns.
          type: [array, 'null']
          items: {type: number}
        orientation:
          description: >-
            Image Orientation (Patient): the direction of a row, then of a column (patient
            coordinates, LPS).
          type: [array, 'null']
          minItems: 6
          maxItems: 6
          items: {type: number}
        slice_positions_mm:
          description: >-
            Image Position (Patient) of each slice of the first phase, mm, in the order
            `slice.png` numbers them (empty without a volume).
          type: array
          items:
            type: array
            minItems: 3
            maxItems: 3
            items: {type: number}
        slice_spacing_mm: {type: [number, 'null']}
        z_range_mm:
          description: First and last slice position along the slice normal (z for axial slices).
          type: [array, 'null']
          items: {type: number}
        heart_rate_bpm: {type: [number, 'null']}
        heart_rate_source:
          enum: [heart_rate, nominal_interval, null]
        problems:
          type: array
          items: {$ref: '#/components/schemas/LayoutProblem'}
        unused_instances:
          type: array
          description: Instances stored but not part of the volume (reports, scouts, colour images).
          items:
            type: object
            additionalProperties: false
            required: [sop_instance_uid, reason]
            properties:
              sop_instance_uid: {type: string}
              reason: {type: string}
        links: {$ref: '#/components/schemas/StudyLinks'}
    PatientAnalyses:
      type: object
      additionalProperties: false
      required: [patient_id, studies, links]
      properties:
        patient_id: {type: string}
        studies:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [study_uid, study_date, description, analyses, links]
            properties:
              study_uid: {type: string}
              study_date:
                type: [string, 'null']
                format: date
                description: The Study Date (0008,0020) of its instances.
              description:
                type: [string, 'null']
                description: The Study Description (0008,1030) of its instances.
              analyses:
                type: array
                items:
                  type: object
                  additionalProperties: false
                  required: [id, status, created_at, finished_at, verdict, headline, wave_speed_m_s,
                    peak_flow_ml_s, links]
                  properties:
                    id: {type: string, format: uuid}
                    status:
                      type: string
                      enum: [queued, running, succeeded, failed, canceled]
                    created_at: {type: string, format: date-time}
                    finished_at: {type: [string, 'null'], format: date-time}
                    verdict:
                      description: The result's verdict; null until it has one.
                      oneOf:
                        - type: string
                          enum: [measured, bounded_by_priors, not_measurable]
                        - type: 'null'
                    headline: {type: [string, 'null']}
                    wave_speed_m_s:
                      description: The verdict's pulse-wave velocity, m/s, with its 90 % interval.
                      oneOf: [{$ref: '#/components/schemas/VerdictFigure'}, {type: 'null'}]
                    peak_flow_ml_s:
                      description: The verdict's peak inlet flow, ml/s, with its band.
                      oneOf: [{$ref: '#/components/schemas/VerdictFigure'}, {type: 'null'}]
                    links:
                      type: object
                      additionalProperties: false
                      required: [self]
                      properties:
                        self: {type: string}
              links: {$ref: '#/components/schemas/StudyLinks'}
        links:
          type: object
          additionalProperties: false
          required: [self]
          properties:
            self: {type: string}
    StudyList:
      type: object
      additionalProperties: false
      required: [items, next_cursor]
      properties:
        items:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [study_uid, created_at, updated_at, instances, series, size_bytes, modalities,
              description, study_date, patient_id, links]
            properties:
              study_uid: {type: string}
              created_at: {type: string, format: date-time}
              updated_at: {type: string, format: date-time}
              instances: {type: integer}
              series: {type: integer}
              size_bytes: {type: integer}
              modalities:
                type: array
                items: {type: string}
              description:
                type: [string, 'null']
                description: The Study Description (0008,1030) of its instances.
              study_date:
                type: [string, 'null']
                format: date
                description: The Study Date (0008,0020) of its instances.
              patient_id:
                type: [string, 'null']
                description: The Patient ID (0010,0020) of its instances (null when none).
              links: {$ref: '#/components/schemas/StudyLinks'}
        next_cursor: {type: [string, 'null']}
    Problem:
      type: object
      description: An RFC 9457 problem details document.
      required: [type, title, status, detail]
      properties:
        type:
          type: string
          description: Always `about:blank`.
          examples: [about:blank]
        title:
          type: string
          description: The HTTP status' reason phrase (e.g. `Unprocessable Entity`); `Analysis abandoned` in the `error` of an analysis whose worker stopped on every attempt.
        status:
          type: integer
          description: The HTTP status code.
        detail:
          type: string
          description: What went wrong, in words a user can act on.
        field:
          type: string
          description: >-
            Path of the value at fault, for validation errors (e.g. `areas.phases[3]`,
            `options.harmonics`, `limit`). Absent when not applicable.
    AreaTable:
      type: object
      description: >-
        Cross-sectional areas of one vessel segment over one cardiac cycle.
        `areas_cm2[i][j]` is the area at phase `phases[i]` and position `positions_cm[j]`.
        Limits: at most 100 phases, 2000 positions and 100,000 areas (phases × positions);
        positions within ±1000 cm, at least 0.001 cm apart, over a segment of at most 100 cm.
        The robust method needs at least 3 phases, 5 positions and a 1 cm segment.
      additionalProperties: false
      required: [heart_rate_bpm, phases, positions_cm, areas_cm2]
      properties:
        heart_rate_bpm:
          type: number
          minimum: 20
          maximum: 250
          description: Heart rate, beats per minute (the cardiac period is 60 / heart_rate_bpm s).
        phases:
          type: array
          minItems: 1
          maxItems: 100
          uniqueItems: true
          description: >-
            Strictly increasing fractions of the R-R interval, each in [0, 1). At least
            2 × harmonics + 1 of them are needed for options.harmonics, 3 at the least.
          items:
            type: number
            minimum: 0
            exclusiveMaximum: 1
        positions_cm:
          type: array
          minItems: 2
          maxItems: 2000
          uniqueItems: true
          description: >-
            Strictly increasing positions along the centerline, cm (x = 0 nearest the heart),
            at least 0.001 cm apart, the last at most 100 cm beyond the first. The segment must
            be at least two blocks long (2 × block_length_cm).
          items:
            type: number
            minimum: -1000
            maximum: 1000
        areas_cm2:
          type: array
          description: One row per phase, each with one area per position, cm² (0.0001-1000).
          maxItems: 100
          items:
            type: array
            maxItems: 2000
            items:
              type: number
              minimum: 0.0001
              maximum: 1000
        temporal_window_s:
          type: [number, 'null']
          minimum: 0
          maximum: 0.5
          description: >-
            The scanner's temporal window the phase images were reconstructed over, s (its full
            width at half maximum; 0 = instantaneous samples), when the table's maker knows it;
            less than half the cardiac period. `ctaflow phantom` states it; a study analysis
            carries the study's.
        error_correlation_mm:
          type: [number, 'null']
          minimum: 0
          maximum: 1000
          description: >-
            The length along the segment over which the table's maker shares an area error (the
            integrated correlation length of its smoothing), mm, when it knows it; at most the
            segment's length. A segmented table states its wall smoother's (11.9 slices, over the
            cosine of the centerline's tilt). With it (and area_error_sd_cm2, when given) the
            robust estimator's likelihood takes the area errors as white errors through a
            second-difference smoother of this correlation length, independent between phases.
        area_error_sd_cm2:
          type: [array, 'null']
          items:
            type: number
            exclusiveMinimum: 0
            maximum: 1000
          description: >-
            The standard deviation of one phase's area error at each position, cm² (one value
            per position), when the table's maker can tell it. A segmented table reads it from
            the images: the scatter of the contours' pulsatile areas between neighbouring slices,
            through its wall smoother. Only its shape along the segment enters the likelihood;
            the size comes from the fit's residual.
    AnalysisOptions:
      type: object
      description: >-
        Analysis options. Every field is optional; the defaults are the paper's. Cross-field
        rules: mean_flow_min_cm3_s < mean_flow_max_cm3_s, wave_speed_min_cm_s <
        wave_speed_max_cm_s, alpha_search_min < alpha_search_max when both are given and the
        search range (given or default) spanning at most 12 decades; with the paper's method,
        at least 2 × harmonics + 1 phases and a segment of at least 2 × block_length_cm.
        A request is also refused (422, naming the field that contributes most) when its
        estimated work exceeds the server's budget per job (`--job-budget-seconds`, 60 s by
        default; the work grows with phases × positions, harmonics, curve_points,
        scan_points_per_decade, bootstrap_draws and the segment's length) or its result
        would hold more than 2,000,000 values (curve_points × positions per method).
      additionalProperties: false
      properties:
        block_length_cm:
          type: number
          exclusiveMinimum: 0
          maximum: 100
          default: 1.0
          description: Length of each of the two distal blocks, cm.
        mean_flow_min_cm3_s:
          type: number
          exclusiveMinimum: 0
          maximum: 1000000
          default: 66.7
          description: Lower physiological bound on the mean flow, cm³/s (4 l/min).
        mean_flow_max_cm3_s:
          type: number
          exclusiveMinimum: 0
          maximum: 1000000
          default: 100.0
          description: Upper physiological bound on the mean flow, cm³/s (6 l/min).
        harmonics:
          type: [integer, 'null']
          minimum: 1
          maximum: 32
          default: null
          description: >-
            Harmonics of the heart rate in the paper method's trigonometric fit of S in
            time. Null (the default): chosen from the data, and the result's
            diagnostics.harmonics and harmonics_source say which (a fixed 3 gave a mean
            flow of 105.8 cm³/s for a true 80 on a noise-free 20-phase table).
        blood_density_g_cm3:
          type: number
          exclusiveMinimum: 0
          maximum: 10
          default: 1.06
          description: Blood density, g/cm³.
        blood_viscosity_poise:
          type: number
          exclusiveMinimum: 0
          maximum: 10
          default: 0.035
          description: Blood dynamic viscosity, poise (g/(cm·s)).
        report_fractions:
          type: array
          maxItems: 20
          default: [0.1, 0.5, 0.9]
          description: Where along the segment local flows are reported, as fractions of its length.
          items:
            type: number
            minimum: 0
            maximum: 1
        alpha_search_min:
          type: [number, 'null']
          exclusiveMinimum: 0
          maximum: 1.0e+15
          default: null
          description: >-
            Lower end of the alpha search range, cm³/s². Null: from a wave speed of
            0.1 m/s at the table's mean area (alpha = c² sqrt(S)).
        alpha_search_max:
          type: [number, 'null']
          exclusiveMinimum: 0
          maximum: 1.0e+15
          default: null
          description: >-
            Upper end of the alpha search range, cm³/s². Null: from a wave speed of
            50 m/s at the table's mean area (alpha = c² sqrt(S)).
        scan_points_per_decade:
          type: integer
          minimum: 2
          maximum: 100
          default: 12
          description: Points of the log-spaced alpha scan per decade.
        curve_points:
          type: integer
          minimum: 3
          maximum: 2001
          default: 101
          description: Samples of the returned curves over one cycle (t = 0 and t = T both included).
        method:
          $ref: '#/components/schemas/Method'
        cardiac_output_l_min:
          type: [number, 'null']
          exclusiveMinimum: 0
          maximum: 100
          default: null
          description: >-
            A measured cardiac output, l/min, used as the robust method's mean flow (which the
            areas cannot determine). Null: the middle of the mean-flow bounds.
        stroke_volume_ml:
          type: [number, 'null']
          exclusiveMinimum: 0
          maximum: 1000
          default: null
          description: >-
            A measured stroke volume, ml, instead of a cardiac output (not both): the mean flow is
            it times the table's heart rate.
        mean_flow_prior_source:
          type: [string, 'null']
          minLength: 1
          maxLength: 64
          default: null
          description: >-
            Where the cardiac output or stroke volume comes from (echo, MRI, ...); stated in the
            verdict and the report. Needs one of them.
        mean_flow_prior_date:
          type: [string, 'null']
          pattern: '^[0-9]{4}-[0-9]{2}-[0-9]{2}$'
          default: null
          description: When the cardiac output or stroke volume was measured, YYYY-MM-DD.
        wave_speed_min_cm_s:
          type: number
          exclusiveMinimum: 0
          maximum: 100000
          default: 100.0
          description: >-
            Slow end of the robust method's wave-speed grid, cm/s (raised to twice the assumed
            mean velocity when that is higher).
        wave_speed_max_cm_s:
          type: number
          exclusiveMinimum: 0
          maximum: 100000
          default: 5000.0
          description: Fast end of the robust method's wave-speed grid, cm/s.
        wave_speed_prior:
          description: >-
            A log-normal prior on the wave speed for the robust method; with it the reported wave
            speed is the posterior median and its interval the posterior 5-95 %. Null: none (the
            data alone). `{}` selects the defaults.
          oneOf:
            - $ref: '#/components/schemas/WaveSpeedPrior'
            - type: 'null'
          default: null
        wave_speed_model_error:
          type: number
          minimum: 0
          maximum: 1
          default: 0.03
          description: >-
            Relative standard deviation of the robust wave speed's model error, added in
            quadrature to its interval.
        bootstrap_draws:
          type: integer
          minimum: 0
          maximum: 1000
          default: 50
          description: Draws of the parametric bootstrap for the robust flow band (0 = no band).
        bootstrap_seed:
          type: integer
          minimum: 0
          default: 1
          description: Seed of the bootstrap, so results are reproducible.
        temporal_window_s:
          type: [number, 'null']
          minimum: 0
          maximum: 0.5
          default: null
          description: >-
            The scanner's temporal window, s: its full width at half maximum (0 = the phases are
            instantaneous samples); less than half the cardiac period. Both methods undo its
            attenuation of each harmonic and leave out the harmonics it all but removes. Null:
            the study's acquisition timing (DICOM) or the area table's own temporal_window_s,
            else 0.125 s with a warning (and the robust band spans 75-175 ms).
    Method:
      type: string
      description: >-
        Which estimator(s) to run: `paper` (the block method: the top-level fields), `robust`
        (the estimator of docs/method.md section 6: `robust`; the paper's fields are then null and
        status is `not_run`), or `both`.
      enum: [paper, robust, both]
      default: both
    WaveSpeedPrior:
      type: object
      additionalProperties: false
      description: ln c ~ N(ln median_cm_s, sigma_log²).
      properties:
        median_cm_s:
          type: number
          exclusiveMinimum: 0
          maximum: 100000
          default: 500.0
          description: Median of the prior, cm/s.
        sigma_log:
          type: number
          exclusiveMinimum: 0
          maximum: 10
          default: 0.5
          description: Standard deviation of ln c.
    AreaTableInput:
      type: object
      description: The body of an area-table analysis.
      additionalProperties: false
      required: [areas]
      properties:
        areas:
          $ref: '#/components/schemas/AreaTable'
        options:
          $ref: '#/components/schemas/AnalysisOptions'
    JobStatus:
      type: string
      description: Where an analysis is in its life.
      enum: [queued, running, succeeded, failed, canceled]
    Links:
      type: object
      required: [self, curves_csv, plots, deliveries]
      properties:
        self:
          type: string
          description: This analysis, `/v1/analyses/{id}`.
        curves_csv:
          type: string
          description: Its flow curves as CSV, `/v1/analyses/{id}/curves.csv` (409 until it has succeeded with curves).
        plots:
          type: object
          description: >-
            Plot name -> URL of its SVG (`/v1/analyses/{id}/plots/{name}.svg`); empty until the
            analysis has succeeded.
          additionalProperties:
            type: string
        slice_png:
          type: string
          description: Study analyses, once succeeded - `/v1/analyses/{id}/slice.png`, a slice with its segmented contour.
        straightened_png:
          type: string
          description: >-
            Study analyses, once succeeded - `/v1/analyses/{id}/straightened.png`, the segment
            straightened with its measured wall.
        report_pdf:
          type: string
          description: Once succeeded - `/v1/analyses/{id}/report.pdf`, the PDF report.
        report_dcm:
          type: string
          description: Study analyses, once succeeded - `/v1/analyses/{id}/report.dcm`, the Comprehensive SR.
        report_pdf_dcm:
          type: string
          description: Study analyses, once succeeded - `/v1/analyses/{id}/report-pdf.dcm`, the Encapsulated PDF.
        deliveries:
          type: string
          description: '`/v1/analyses/{id}/deliveries`, the report deliveries.'
        study:
          type: string
          description: Study analyses - `/v1/studies/{study_uid}`, the analysed study.
        flow_field:
          type: string
          description: Once succeeded - `/v1/analyses/{id}/flow-field`, the flow field q(t, x).
        contours:
          type: string
          description: Study analyses, once succeeded - `/v1/analyses/{id}/contours`, the contours of every slice and phase.
    FlowField:
      type: object
      additionalProperties: false
      required: [t_s, positions_cm, flow_field_cm3_s]
      properties:
        t_s:
          type: array
          description: One cardiac cycle, s; t = 0 and t = T both included.
          items: {type: number}
        positions_cm:
          type: array
          description: The table's positions, cm.
          items: {type: number}
        flow_field_cm3_s:
          type: array
          description: q(t, x), cm³/s; `flow_field_cm3_s[k][j]` at `t_s[k]`, `positions_cm[j]`.
          items:
            type: array
            items: {type: number}
    Contours:
      type: object
      additionalProperties: false
      required: [contours]
      properties:
        contours:
          $ref: '#/components/schemas/PhaseContours'
    Analysis:
      type: object
      description: An analysis (a job and, once done, its result).
      required:
        - id
        - kind
        - status
        - progress
        - stage
        - attempts
        - max_attempts
        - cancel_requested
        - created_at
        - updated_at
        - started_at
        - finished_at
        - error
        - study_uid
        - summary
        - stale
        - links
      properties:
        study_uid:
          type: [string, 'null']
          description: The analysed study's Study Instance UID; null for an area-table analysis.
        id:
          type: string
          description: UUIDv7; ids sort by creation time.
        kind:
          type: string
          description: >-
            `area_table` for an area table posted to /v1/analyses, `study` for a study analysed
            through /v1/studies/{study_uid}/analyses.
          enum: [area_table, study]
        status:
          $ref: '#/components/schemas/JobStatus'
        progress:
          type: number
          minimum: 0
          maximum: 1
          description: Progress, 0 to 1.
        stage:
          type: [string, 'null']
          description: What the worker is doing (`starting`, `flow`, `done`, `failed`); null while queued.
        attempts:
          type: integer
          description: Attempts started so far (a job whose worker died is retried).
        max_attempts:
          type: integer
          description: Attempts before a job whose worker keeps dying is failed.
        stale:
          type: [object, 'null']
          additionalProperties: false
          required: [since, reason]
          description: >-
            Null, unless an instance of the analysed study was replaced afterwards
            (`--overwrite-instances`): the result no longer describes the stored study.
          properties:
            since: {type: string, format: date-time}
            reason: {type: string}
        cancel_requested:
          type: boolean
          description: A cancel was requested while the analysis was running.
        created_at:
          type: string
          format: date-time
          description: RFC 3339, UTC.
        updated_at:
          type: string
          format: date-time
          description: RFC 3339, UTC.
        started_at:
          type: [string, 'null']
          format: date-time
          description: When a worker first took the analysis; null before.
        finished_at:
          type: [string, 'null']
          format: date-time
          description: When it reached a final status; null before.
        error:
          description: Why a failed analysis failed, as a problem document; null otherwise.
          oneOf:
            - $ref: '#/components/schemas/Problem'
            - type: 'null'
        summary:
          description: The result's key numbers, once the analysis has succeeded; null before.
          oneOf:
            - $ref: '#/components/schemas/AnalysisSummary'
            - type: 'null'
        result:
          $ref: '#/components/schemas/Reconstruction'
          description: >-
            The engine's full result. Present only when reading a single analysis
            (GET /v1/analyses/{id}) that has succeeded; absent otherwise.
        deliveries:
          type: array
          description: >-
            The report deliveries to the configured destinations (single-analysis GET only;
            a succeeded study analysis gets one per destination).
          items:
            $ref: '#/components/schemas/Delivery'
        links:
          $ref: '#/components/schemas/Links'
    Delivery:
      type: object
      description: >-
        One report delivery (the SR and the Encapsulated PDF, in one STOW-RS request) to one
        configured destination, worked by the durable outbox.
      additionalProperties: false
      required: [destination, state, attempts, max_attempts, next_attempt_at, last_error, delivered_at, created_at, updated_at]
      properties:
        destination:
          type: string
          description: The destination's configured name.
        state:
          type: string
          description: >-
            `pending` (due at next_attempt_at), `sending` (an attempt in flight; taken back
            when its sender died), `delivered`, or `failed` (every attempt spent).
          enum: [pending, sending, delivered, failed]
        attempts:
          type: integer
          description: Attempts started so far.
        max_attempts:
          type: integer
        next_attempt_at:
          type: [string, 'null']
          format: date-time
          description: When the next attempt is due (pending only).
        last_error:
          type: [string, 'null']
          description: Why the last attempt failed; null once delivered.
        delivered_at:
          type: [string, 'null']
          format: date-time
        created_at:
          type: string
          format: date-time
        updated_at:
          type: string
          format: date-time
    DeliveryList:
      type: object
      additionalProperties: false
      required: [items]
      properties:
        items:
          type: array
          items:
            $ref: '#/components/schemas/Delivery'
    AnalysisSummary:
      type: object
      description: Key numbers of a succeeded analysis (the same as in its `result`).
      required: [result_status, alpha_opt, alpha_min, alpha_max, mse, mean_flow, kotin, verdict]
      properties:
        verdict:
          description: >-
            The result's verdict, what a list shows first (null for analyses stored before
            verdicts): job status and verdict are separate things.
          oneOf:
            - $ref: '#/components/schemas/Verdict'
            - type: 'null'
        result_status:
          description: The result's `status`.
          oneOf:
            - $ref: '#/components/schemas/Status'
            - type: 'null'
        alpha_opt:
          type: [number, 'null']
          description: The optimal alpha, cm³/s².
        alpha_min:
          type: [number, 'null']
          description: Lower end of alpha_opt's feasible interval when set by a mean-flow bound, cm³/s².
        alpha_max:
          type: [number, 'null']
          description: Upper end of alpha_opt's feasible interval when set by a mean-flow bound, cm³/s².
        mse:
          type: [number, 'null']
          description: RMS flow mismatch between the two blocks at alpha_opt, cm³/s.
        mean_flow:
          type: [number, 'null']
          description: The paper's mean flow over the cycle, cm³/s (set by its bounds unless identified).
        kotin:
          type: [boolean, 'null']
          description: Whether Kotin's condition holds at alpha_opt.
    AnalysisList:
      type: object
      required: [items, next_cursor]
      properties:
        items:
          type: array
          description: Analyses, newest first, without `result`.
          items:
            $ref: '#/components/schemas/Analysis'
        next_cursor:
          type: [string, 'null']
          description: Pass as `cursor` for the next (older) page; null on the last page.
    Health:
      type: object
      required: [status]
      properties:
        status:
          type: string
          const: ok
    Ready:
      type: object
      required: [status, database]
      properties:
        status:
          type: string
          const: ready
        database:
          type: object
          description: >-
            The store this server sees: the embedded SQLite under its data directory, or the
            PostgreSQL database of `--database-url` that several servers may share.
          required: [backend, migration]
          properties:
            backend:
              type: string
              enum: [sqlite, postgres]
            migration:
              type: integer
              description: The version of the latest migration applied.
        dicom:
          type: object
          description: The DIMSE (C-ECHO / C-STORE) listener, present when `--dicom-listen` is set.
          required: [listen, ae_title, active_associations]
          properties:
            listen:
              type: string
              description: The bound address.
            ae_title:
              type: string
            active_associations:
              type: integer
              minimum: 0
    Status:
      type: string
      description: >-
        Whether the mathematics gave an answer. `ok`: alpha_opt and the flows are given.
        `no_admissible_solution`: no alpha in the search range gives both blocks an
        admissible periodic solution. `no_feasible_alpha`: admissible alphas exist, but
        none gives a mean flow within the bounds. `segment_inadmissible`: alpha_opt was
        found, but the whole segment has no admissible solution at it. `not_run`: the
        paper's method was not run (options.method = `robust`).
      enum: [ok, no_admissible_solution, no_feasible_alpha, segment_inadmissible, not_run]
    Edge:
      type: string
      description: Which edge of its piece of the feasible set alpha_opt sits on.
      enum: [low, high]
    EdgeBound:
      type: string
      description: >-
        What bounds an edge of a piece of the feasible set. `mean_flow_min`: the block mean
        flow equals mean_flow_min_cm3_s. `mean_flow_max`: it equals mean_flow_max_cm3_s.
        `admissibility`: beyond it a block has no admissible periodic solution.
        `search_range`: the end of the alpha search range.
      enum: [mean_flow_min, mean_flow_max, admissibility, search_range]
    Inadmissible:
      type: string
      description: >-
        Why a block has no physically admissible periodic solution at some alpha.
        `no_real_solution`: the discriminant (tr M)² - 4 det M of the monodromy matrix is
        negative, so there is no real fixed point. `discontinuous`: every periodic solution
        blows up within the cycle. `non_positive_mean`: the continuous periodic solutions all
        have a non-positive mean. `invalid_area`: the fitted area is not positive on the
        block. `degenerate`: the monodromy is (numerically) the identity or the values
        overflow.
      enum: [no_real_solution, discontinuous, non_positive_mean, invalid_area, degenerate]
    Piece:
      type: object
      description: One interval of the feasible set of alpha (both blocks admissible, mean flow within bounds).
      required: [alpha_low, alpha_high, low_bound, high_bound]
      properties:
        alpha_low:
          type: number
          description: Lower end, cm³/s².
        alpha_high:
          type: number
          description: Upper end, cm³/s².
        low_bound:
          $ref: '#/components/schemas/EdgeBound'
        high_bound:
          $ref: '#/components/schemas/EdgeBound'
    ConsistencyProfile:
      type: object
      required: [alpha, consistency, block_mean_flow_cm3_s]
      properties:
        alpha:
          type: array
          items: {type: number}
          description: alpha, cm³/s².
        consistency:
          type: array
          items: {type: [number, 'null']}
          description: I(alpha), (cm³/s)² s; null where a block has no admissible solution.
        block_mean_flow_cm3_s:
          type: array
          items: {type: [number, 'null']}
          description: qbar(alpha), cm³/s.
    Scan:
      type: object
      description: The log-spaced scan of alpha over the search range; the arrays are parallel.
      required: [alpha, block_mean_flow_cm3_s, consistency, inadmissible]
      properties:
        alpha:
          type: array
          description: Scanned alphas, cm³/s².
          items:
            type: number
        block_mean_flow_cm3_s:
          type: array
          description: The two blocks' mean flow at each alpha, cm³/s; null where a block is inadmissible.
          items:
            type: [number, 'null']
        consistency:
          type: array
          description: >-
            The consistency functional I(alpha), the squared mismatch of the two blocks' flows
            at their common section integrated over the cycle, (cm³/s)² s; null where a block
            is inadmissible.
          items:
            type: [number, 'null']
        inadmissible:
          type: array
          description: Null where both blocks are admissible; otherwise why not.
          items:
            oneOf:
              - $ref: '#/components/schemas/Inadmissible'
              - type: 'null'
    LocalFlow:
      type: object
      description: The flow at one reported position.
      required: [position_cm, fraction, flow_cm3_s]
      properties:
        position_cm:
          type: number
          description: Position along the centerline, cm.
        fraction:
          type: number
          description: The position as a fraction of the segment length.
        flow_cm3_s:
          type: array
          description: Q(t) at this position at the times `t_s`, cm³/s.
          items:
            type: number
    Curves:
      type: object
      description: The flow over one cardiac cycle at alpha_opt.
      required:
        - t_s
        - inlet_flow_cm3_s
        - local_flows
        - sensitivity_s
        - positions_cm
        - riccati_a
        - riccati_b
        - riccati_c
      properties:
        t_s:
          type: array
          description: Sample times over one cardiac cycle, s (t = 0 and t = T both included).
          items:
            type: number
        inlet_flow_cm3_s:
          type: array
          description: Q(t) at x = 0, cm³/s.
          items:
            type: number
        local_flows:
          type: array
          description: Q(t) at the positions of `options.report_fractions`.
          items:
            $ref: '#/components/schemas/LocalFlow'
        sensitivity_s:
          type: [array, 'null']
          description: >-
            P(t) = dQ/dalpha, s (flow per alpha: cm³/s per cm³/s²); null where the Floquet
            multiplier is 1 and P is not unique.
          items:
            type: number
        positions_cm:
          type: array
          description: The table's positions, cm.
          items:
            type: number
        flow_field_cm3_s:
          type: array
          description: >-
            q(t, x), cm³/s; `flow_field_cm3_s[k][j]` at `t_s[k]`, `positions_cm[j]`. In
            `ctaflow analyze`'s result; the API serves it at `links.flow_field`
            (`GET /v1/analyses/{id}/flow-field`), not in `result`.
          items:
            type: array
            items:
              type: number
        riccati_a:
          type: array
          description: >-
            Riccati coefficient A(t) of the whole segment at alpha_opt, for the phase picture
            Q' = A Q² + B Q + C; cm⁻³.
          items:
            type: number
        riccati_b:
          type: array
          description: Riccati coefficient B(t), s⁻¹.
          items:
            type: number
        riccati_c:
          type: array
          description: Riccati coefficient C(t) at alpha_opt, cm³/s².
          items:
            type: number
    Reynolds:
      type: object
      description: >-
        Reynolds number Re = rho v D / eta (v = q/S, D = 2 sqrt(S/pi)) at the table's positions;
        dimensionless.
      required: [position_cm, mean, peak]
      properties:
        position_cm:
          type: array
          description: Positions, cm.
          items:
            type: number
        mean:
          type: array
          description: Cycle mean of Re at each position.
          items:
            type: number
        peak:
          type: array
          description: Maximum of |Re| over the cycle at each position.
          items:
            type: number
    Womersley:
      type: object
      description: >-
        Womersley number D sqrt(omega rho / eta) (D = 2 sqrt(mean S / pi), omega the heart's
        angular frequency) at the table's positions; dimensionless.
      required: [position_cm, value]
      properties:
        position_cm:
          type: array
          description: Positions, cm.
          items:
            type: number
        value:
          type: array
          items:
            type: number
    BlockDiagnostics:
      type: object
      description: One distal block's solve at alpha_opt.
      required:
        - x_start_cm
        - x_end_cm
        - discriminant
        - continuous_solutions
        - mean_flow_cm3_s
        - max_velocity_ratio
        - floquet_multiplier
        - kotin
        - inadmissible
      properties:
        x_start_cm:
          type: number
          description: Start of the block, cm.
        x_end_cm:
          type: number
          description: End of the block, cm.
        discriminant:
          type: [number, 'null']
          description: (tr M)² - 4 det M of the block's monodromy matrix M; null when not computed.
        continuous_solutions:
          type: integer
          minimum: 0
          description: How many real fixed points were continuous periodic solutions.
        mean_flow_cm3_s:
          type: [number, 'null']
          description: Mean flow of the chosen periodic solution, cm³/s; null when inadmissible.
        max_velocity_ratio:
          type: [number, 'null']
          description: max over t of |u|/c at the block's two ends (c² = alpha / sqrt(S)); null when inadmissible.
        floquet_multiplier:
          type: [number, 'null']
          description: Derivative of the Poincaré map at the fixed point (det M / v(T)²); null when inadmissible.
        kotin:
          type: [boolean, 'null']
          description: Whether Kotin's condition -A·C > 0 holds for all t on the block at alpha_opt.
        inadmissible:
          description: Why the block has no admissible solution; null when it has one.
          oneOf:
            - $ref: '#/components/schemas/Inadmissible'
            - type: 'null'
    Diagnostics:
      type: object
      description: What a researcher needs to judge the result.
      required:
        - identified
        - optimum_on_edge
        - max_velocity_ratio
        - consistency_curvature
        - alpha_relative_width
        - fit_residual_cm2
        - fit_residual_relative
        - floquet_multiplier
        - upstream_block
        - downstream_block
        - integration_steps
        - evaluations
        - harmonics
        - harmonics_source
        - harmonic_snr
      properties:
        identified:
          type: boolean
          description: >-
            True only when alpha_opt is an interior minimum of I, the solution is subsonic,
            the fit explains the data and I is curved at the optimum. False: alpha_opt and
            the flow are bounded by the priors, not measured.
        optimum_on_edge:
          description: >-
            alpha_opt on an edge of its piece of the feasible set: set by the bounds (the
            cardiac-output prior or admissibility), not by the data. Null: interior, or no optimum.
          oneOf:
            - $ref: '#/components/schemas/Edge'
            - type: 'null'
        max_velocity_ratio:
          type: [number, 'null']
          description: >-
            max over t and x of |u| / c along the segment at alpha_opt (near 1: a spurious
            near-sonic branch); dimensionless.
        consistency_curvature:
          type: [number, 'null']
          description: d²I / d(ln alpha)² at alpha_opt, (cm³/s)² s.
        alpha_relative_width:
          type: [number, 'null']
          description: >-
            Relative change of alpha that doubles I (sqrt(2 I / I'')), a width of the minimum;
            dimensionless. Null when I is not curved upward.
        fit_residual_cm2:
          type: number
          description: RMS of data minus the trigonometric fit, cm².
        fit_residual_relative:
          type: number
          description: The fit residual as a fraction of the pulsatile RMS of the area.
        floquet_multiplier:
          type: [number, 'null']
          description: exp(∫ (2AQ + B) dt) of the whole segment at alpha_opt; dimensionless.
        upstream_block:
          description: The upstream block at alpha_opt; null without an optimum.
          oneOf:
            - $ref: '#/components/schemas/BlockDiagnostics'
            - type: 'null'
        downstream_block:
          description: The downstream block at alpha_opt; null without an optimum.
          oneOf:
            - $ref: '#/components/schemas/BlockDiagnostics'
            - type: 'null'
        integration_steps:
          type: integer
          minimum: 0
          description: Fixed RK4 steps per cycle used for every ODE.
        evaluations:
          type: integer
          minimum: 0
          description: Block-pair evaluations made.
        harmonics:
          type: integer
          minimum: 1
          maximum: 32
          description: >-
            Harmonics of the heart rate in the trigonometric fit of S in time (with
            options.method "robust": every harmonic the phases resolve, for the fit
            diagnostics).
        harmonics_source:
          type: string
          enum: [options, data]
          description: >-
            `options`: options.harmonics gave them. `data`: options.harmonics was null and
            the data chose them: the highest harmonic whose signal, averaged along the
            segment, is at least the noise of its estimate (measured from second
            differences of its coefficients between neighbouring positions), up to
            floor((N - 1) / 2) for N phases.
        harmonic_snr:
          type: array
          items:
            type: number
            minimum: 0
          description: >-
            With harmonics chosen from the data, each resolved harmonic's (1, 2, ...)
            signal-to-noise power ratio; the choice is the highest at or above 1 (a harmonic
            below a millionth of the strongest one's amplitude counts 0). Empty when the
            options gave the harmonics or the table has fewer than 5 positions (then every
            resolved harmonic is used).
    RobustLocalFlow:
      type: object
      description: The robust flow at one reported position, with its band.
      required: [position_cm, fraction, flow_cm3_s, flow_q05_cm3_s, flow_q95_cm3_s]
      properties:
        position_cm:
          type: number
          description: Position along the centerline, cm.
        fraction:
          type: number
          description: The position as a fraction of the segment length.
        flow_cm3_s:
          type: array
          description: q(t) at this position at the times `t_s`, cm³/s.
          items:
            type: number
        flow_q05_cm3_s:
          description: Lower end of the 5-95 % band, cm³/s; null without bootstrap draws.
          oneOf:
            - type: array
              items:
                type: number
            - type: 'null'
        flow_q95_cm3_s:
          description: Upper end of the 5-95 % band, cm³/s; null without bootstrap draws.
          oneOf:
            - type: array
              items:
                type: number
            - type: 'null'
    RobustCurves:
      type: object
      description: >-
        The robust method's flows on the same times as the paper's curves. The bands are of
        the pulsatile part (the mean flow is a prior and has none): pointwise 5-95 % quantiles
        of a parametric bootstrap, widened by one factor until 90 % of the bootstrap curves
        stay inside at all but 10 % of their samples.
      required: [t_s, inlet_flow_cm3_s, inlet_flow_q05_cm3_s, inlet_flow_q95_cm3_s, local_flows]
      properties:
        t_s:
          type: array
          description: One cardiac cycle, t = 0 and t = T both included, s.
          items:
            type: number
        inlet_flow_cm3_s:
          type: array
          description: Q(t) at x = 0, cm³/s (its mean is `mean_flow`).
          items:
            type: number
        inlet_flow_q05_cm3_s:
          description: Lower end of the band, cm³/s; null without bootstrap draws.
          oneOf:
            - type: array
              items:
                type: number
            - type: 'null'
        inlet_flow_q95_cm3_s:
          description: Upper end of the band, cm³/s; null without bootstrap draws.
          oneOf:
            - type: array
              items:
                type: number
            - type: 'null'
        local_flows:
          type: array
          items:
            $ref: '#/components/schemas/RobustLocalFlow'
    RobustDiagnostics:
      type: object
      required:
        - harmonics
        - wave_speed_harmonics
        - window_gains
        - window_dropped_harmonics
        - wave_speed_grid_cm_s
        - wave_speed_mle_cm_s
        - wave_speed_profile_ci90_cm_s
        - posterior
        - birge_ratio
        - noise_correlation_samples
        - aliased_harmonics
        - unresolved_flow_rms_cm3_s
        - windows
        - gauss_newton_iterations
        - bootstrap_draws
      properties:
        harmonics:
          type: integer
          minimum: 0
          description: >-
            Harmonics of S used per slice: of the floor((N - 1) / 2) that N phases resolve, those
            the temporal window leaves at >= 0.3 of their amplitude for every window shape.
        wave_speed_harmonics:
          type: integer
          minimum: 0
          description: >-
            The harmonics (1 to this) the wave speed is fitted on: the bins below the first
            whose aliases (harmonic N - m folded into bin m, seen through the window) would carry
            a twentieth of its signal, estimated from the area spectrum; the flow uses all.
        window_gains:
          type: array
          items:
            type: number
          description: >-
            The window's nominal gain at each used harmonic (1, 2, ...): the mean transfer of
            window profiles from a box to a Hann of the window's width. The flow's harmonics are
            the fitted waves divided by it; the band spans the shapes.
        window_dropped_harmonics:
          type: array
          items:
            type: integer
            minimum: 1
          description: >-
            Harmonics the phases resolve but the window all but removes: left out of the fit and
            the curves (their flow is in the band).
        wave_speed_grid_cm_s:
          type: array
          minItems: 2
          maxItems: 2
          items:
            type: number
          description: The wave-speed grid searched, [slow, fast] ends, cm/s.
        wave_speed_mle_cm_s:
          type: [number, 'null']
          description: The maximum-likelihood wave speed, cm/s; null beyond the grid's fast end.
        wave_speed_profile_ci90_cm_s:
          type: array
          minItems: 2
          maxItems: 2
          items:
            type: [number, 'null']
          description: The 90 % profile-likelihood interval before the model-error term, cm/s.
        posterior:
          type: boolean
          description: Whether wave_speed_cm_s is the posterior median under the prior.
        birge_ratio:
          type: number
          description: >-
            How much more the harmonics disagree about c than their noise allows (1 =
            consistent), under the table's stated error covariance where it states one; the
            interval and the band's model-error part grow with its square root (with a stated
            covariance, only where the disagreement is significant at 90 %).
        noise_correlation_samples:
          type: number
          minimum: 1
          description: >-
            How many neighbouring positions share an area error. When the table states its
            errors (error_correlation_mm, area_error_sd_cm2): how many the stated covariance
            shares along the wave speed's direction (Dᴴ Σ D / |D|², near the stated correlation
            length in positions), and the likelihood is that covariance's. Otherwise the
            residual's integrated correlation time along the segment, corrected for what the fit
            takes out of it (1 = independent errors, as on a table with white noise), and the
            interval is widened by the square root of the larger of this and birge_ratio.
        aliased_harmonics:
          type: array
          items:
            type: integer
            minimum: 1
          description: >-
            Harmonics above `harmonics` that the data show folded into the bins and whose
            shape along the segment tells them apart from the bins' own waves: fitted beside
            them (for the wave speed and the flow), so they no longer read as flow. Their own
            flow is not in the curves (it is in the band).
        unresolved_flow_rms_cm3_s:
          type: number
          description: >-
            Estimated RMS of the flow harmonics the phases cannot resolve, cm³/s (in the band,
            not in the curves).
        windows:
          type: integer
          minimum: 0
          description: Windows of the momentum balance.
        gauss_newton_iterations:
          type: integer
          minimum: 0
          description: Gauss-Newton iterations of the flow fit.
        bootstrap_draws:
          type: integer
          minimum: 0
          description: Bootstrap draws whose flow fit succeeded.
    CurvesBasis:
      type: string
      description: What a method's flow curves rest on.
      enum: [data, prior]
    WindowSource:
      type: string
      description: >-
        Where an analysis' temporal window came from: `options` (options.temporal_window_s),
        `dicom` (the study's Temporal Resolution (0020,0110), or Revolution Time (0018,9305) ×
        Reconstruction Angle (0018,9319) / 360), `table` (the area table's temporal_window_s) or
        `default` (0.125 s, with a warning).
      enum: [options, dicom, table, default]
    MeanFlowSource:
      type: string
      description: >-
        Where the robust method's mean flow comes from: `prior_bounds_midpoint` (the middle of
        the mean-flow bounds), `cardiac_output` (options.cardiac_output_l_min) or
        `stroke_volume` (options.stroke_volume_ml, as the cardiac output it gives at the table's
        heart rate). Never the areas.
      enum: [prior_bounds_midpoint, cardiac_output, stroke_volume]
    Robust:
      type: object
      description: >-
        The robust estimator (docs/method.md section 6): c from the spatial shape of the area
        harmonics with a 90 % interval, the pulsatile flow from the windowed momentum balance
        with a 5-95 % band, the mean flow from the prior.
      required:
        - wave_speed_cm_s
        - wave_speed_ci90_cm_s
        - alpha
        - alpha_ci90
        - noise_cm2
        - mean_flow
        - mean_flow_source
        - stroke_volume_ml
        - cardiac_output_l_min
        - identified
        - curves
        - curves_basis
        - curves_withheld
        - diagnostics
        - warnings
      properties:
        wave_speed_cm_s:
          type: [number, 'null']
          description: >-
            Pulse-wave velocity, cm/s: maximum likelihood, or the posterior median with a prior;
            null when the areas carry no pulsatile signal or the grid is empty.
        wave_speed_ci90_cm_s:
          type: array
          minItems: 2
          maxItems: 2
          items:
            type: [number, 'null']
          description: 90 % interval [low, high] for c, cm/s, model error included; an end is null when open.
        alpha:
          type: [number, 'null']
          description: alpha = c² sqrt(mean S), cm³/s².
        alpha_ci90:
          type: array
          minItems: 2
          maxItems: 2
          items:
            type: [number, 'null']
          description: The interval of c through alpha = c² sqrt(mean S), cm³/s².
        noise_cm2:
          type: number
          description: >-
            Estimated standard deviation of the area noise per sample, cm², from the two-wave
            fit's residual (a misfit of the model counts as noise).
        mean_flow:
          type: number
          description: The assumed mean flow, cm³/s; a prior, not a measurement.
        mean_flow_source:
          $ref: '#/components/schemas/MeanFlowSource'
        stroke_volume_ml:
          type: number
          description: mean_flow × R-R period, ml (the same prior).
        cardiac_output_l_min:
          type: number
          description: mean_flow in l/min (the same prior).
        identified:
          type: boolean
          description: >-
            Whether the data determine c: a closed interval inside the grid whose 99 % version
            is at most a factor 1.45 wide. Without it the curves are withheld (unless a prior is given).
        curves:
          description: >-
            The robust flows; null when they are withheld (`curves_withheld` says why): a flow at
            a wave speed the data do not determine, without a prior, is not a measurement.
          oneOf:
            - $ref: '#/components/schemas/RobustCurves'
            - type: 'null'
        curves_basis:
          description: >-
            What the curves rest on: `data` (the data identify c) or `prior` (only
            options.wave_speed_prior does); null without curves.
          oneOf:
            - $ref: '#/components/schemas/CurvesBasis'
            - type: 'null'
        curves_withheld:
          type: [string, 'null']
          description: Why there are no curves; null when there are.
        diagnostics:
          $ref: '#/components/schemas/RobustDiagnostics'
        warnings:
          type: array
          description: >-
            Plain-language caveats: the mean flow is a prior, c at an edge of its grid, an open
            interval, c not identified, harmonics that disagree, unresolved harmonics.
          items:
            type: string
    StudyAnalysisRequest:
      type: object
      additionalProperties: false
      properties:
        seed_mm:
          type: array
          minItems: 3
          maxItems: 3
          items: {type: number}
          description: A point inside the descending aorta, patient coordinates (mm). Found automatically when absent.
        segment:
          type: object
          additionalProperties: false
          properties:
            start_mm:
              type: array
              minItems: 3
              maxItems: 3
              items: {type: number}
              description: >-
                Where the segment starts (x = 0). By default 1 cm below where the aorta
                followed upwards from the seed stops (the arch), or below the top of the stack.
            length_cm:
              type: number
              minimum: 1
              maximum: 40
              description: >-
                The longest segment. By default as far as the aorta can be followed down
                (to the first large branch or the end of the stack), at most 40 cm.
        heart_rate_bpm:
          type: number
          minimum: 20
          maximum: 250
          description: Overrides the heart rate recorded in the study.
        options:
          $ref: '#/components/schemas/AnalysisOptions'
    Segmentation:
      type: object
      description: How a study analysis measured its areas (study analyses only).
      required: [seed, quality, centerline_mm, warnings, image]
      properties:
        image:
          type: object
          description: The axial slices the contours are drawn on (what `slice.png` shows).
          required: [rows, columns, pixel_spacing_mm, orientation]
          properties:
            rows: {type: integer, minimum: 1}
            columns: {type: integer, minimum: 1}
            pixel_spacing_mm:
              type: array
              minItems: 2
              maxItems: 2
              items: {type: number}
              description: Between rows, then between columns, mm (Pixel Spacing).
            orientation:
              type: array
              minItems: 6
              maxItems: 6
              items: {type: number}
              description: >-
                Image Orientation (Patient): the direction of a row, then of a column, in
                patient coordinates (LPS).
        seed:
          type: object
          required: [position_mm, source, detail]
          properties:
            position_mm:
              type: array
              items: {type: number}
              description: Patient coordinates, mm.
            source:
              enum: [given, automatic]
            detail: {type: string}
        extent:
          type: object
          description: >-
            Where the measured segment lies and why it starts and ends there. By default the
            aorta is followed from the seed up and down until the contour stops being a round
            lumen or jumps in area (the arch above, a large branch such as the coeliac trunk
            below: the model assumes a segment without branches) or the stack ends; the segment
            starts 1 cm below the upper end and runs to the lower end (at most 40 cm).
            `segment.start_mm` and `segment.length_cm` limit it. (Results stored before the
            extent was reported lack it.)
          required: [start_mm, end_mm, length_cm, start_reason, end_reason, detail]
          properties:
            start_mm:
              type: array
              minItems: 3
              maxItems: 3
              items: {type: number}
              description: The centerline at the segment's start (x = 0), patient coordinates, mm.
            end_mm:
              type: array
              minItems: 3
              maxItems: 3
              items: {type: number}
            length_cm: {type: number, minimum: 0}
            start_reason:
              enum: [requested, below_arch, stack_top]
              description: >-
                `requested`: segment.start_mm; `below_arch`: 1 cm below where the centerline
                bends into the arch (or where the lumen followed upwards stops being round);
                `stack_top`: 1 cm below the top of the stack.
            end_reason:
              enum: [length, branch, lumen_lost, stack_end]
              description: >-
                `length`: segment.length_cm or the 40 cm cap; `branch`: the area jumps between
                neighbouring slices (a large branch, or a leak); `lumen_lost`: the contour stops
                being a round lumen; `stack_end`: the last slice.
            detail: {type: string}
        quality:
          type: object
          required: [contours, not_converged, leaks, bridged, calcium, passed_over, min_circularity, edge_sigma_mm, edge_noise_bias, tilt_deg]
          properties:
            contours: {type: integer}
            not_converged: {type: integer}
            leaks:
              type: integer
              description: Contours whose area differs by more than 20 % from the neighbouring slice's.
            bridged:
              type: integer
              description: >-
                Contours that left the lumen for at most 10 mm of slices (a side branch, a plaque)
                where the lumen then resumed: kept in `contours` with `bridged: true`, and the wall
                surface passes over them.
            calcium:
              type: integer
              description: >-
                Contours with calcium (brighter than 1.5 times the lumen, within 3 mm outside it:
                a calcified plaque, or bone) beside them, `calcium: true` in `contours`. Its blur
                moves the edge found over the cycle, so the wall surface passes over them too,
                unless a third of the slices or more have it.
            passed_over:
              type: integer
              description: >-
                Slices the wall surface passes over in every phase (fitted with weight 0): those
                with a bridged contour or calcium in any phase, those whose contours stand out of
                their neighbours' beyond the noise (a small branch's or a plaque's leak), and the
                slices either side.
            min_circularity: {type: number}
            edge_sigma_mm:
              type: number
              description: Median blur of the lumen edge.
            edge_noise_bias:
              type: number
              description: >-
                Median over the contours of how much larger (a fraction) the area read on single
                edge profiles is than the area reported, which reads profiles averaged along the
                contour. Noise moves the edge towards the wall; the reported areas are likely too
                large by about as much or more. Above 0.005 the result carries a warning.
            tilt_deg:
              type: number
              description: Mean tilt of the centerline from the slice normal.
        centerline_mm:
          type: array
          description: Patient coordinates of the centerline at each position of `areas` (mean over the cycle).
          items:
            type: array
            items: {type: number}
        warnings:
          type: array
          items: {type: string}
        contours:
          $ref: '#/components/schemas/PhaseContours'
    PhaseContours:
      type: array
      description: >-
        Per phase, the segmented contour of every followed slice, in the slice's pixel
        coordinates (row, column). In `ctaflow analyze`'s result; the API serves it at
        `links.contours` (`GET /v1/analyses/{id}/contours`), not in `result`.
      items:
        type: object
        required: [phase_percent, slices]
        properties:
          phase_percent: {type: number}
          slices:
            type: array
            items:
              type: object
              required: [slice, area_mm2, converged, points_px]
              properties:
                slice:
                  type: integer
                  description: Index of the slice along the slice normal (0 = lowest position).
                area_mm2: {type: number}
                converged: {type: boolean}
                bridged:
                  type: boolean
                  description: >-
                    Present and true where the contour left the lumen (a side branch, a plaque)
                    and the lumen resumed within 10 mm: shown, but not part of the wall surface.
                calcium:
                  type: boolean
                  description: >-
                    Present and true where calcium lies just outside the contour (see
                    quality.calcium).
                points_px:
                  type: array
                  items:
                    type: array
                    items: {type: number}
    Verdict:
      type: object
      additionalProperties: false
      required: [verdict, headline, headline_method, figures, reasons]
      properties:
        verdict:
          type: string
          enum: [measured, bounded_by_priors, not_measurable]
          description: >-
            `measured`: the data identify the wave speed and the pulsatile flow within the
            stated intervals. `bounded_by_priors`: numbers exist, but the priors or bounds set
            them, not the data. `not_measurable`: neither method measured anything.
        headline:
          type: string
          description: One sentence for a clinician.
        headline_method:
          description: Whose numbers the headline and `figures` quote; null when nobody's.
          oneOf:
            - type: string
              enum: [robust, paper]
            - type: 'null'
        figures:
          type: object
          additionalProperties: false
          required: [wave_speed_m_s, stroke_volume_ml, cardiac_output_l_min]
          properties:
            wave_speed_m_s:
              oneOf: [{$ref: '#/components/schemas/VerdictFigure'}, {type: 'null'}]
            stroke_volume_ml:
              oneOf: [{$ref: '#/components/schemas/VerdictFigure'}, {type: 'null'}]
            cardiac_output_l_min:
              oneOf: [{$ref: '#/components/schemas/VerdictFigure'}, {type: 'null'}]
            mean_flow_ml_s:
              description: The mean flow the flow figures sit on, ml/s (always a prior).
              oneOf: [{$ref: '#/components/schemas/VerdictFigure'}, {type: 'null'}]
            peak_flow_ml_s:
              description: Peak inlet flow, ml/s, with its band (from `robust_flow`).
              oneOf: [{$ref: '#/components/schemas/VerdictFigure'}, {type: 'null'}]
            minimum_flow_ml_s:
              description: Minimum inlet flow, ml/s, with its band (from `robust_flow`).
              oneOf: [{$ref: '#/components/schemas/VerdictFigure'}, {type: 'null'}]
            backward_flow_fraction:
              description: Backward over forward volume in a cycle, with its band (from `robust_flow`).
              oneOf: [{$ref: '#/components/schemas/VerdictFigure'}, {type: 'null'}]
            mean_flow_prior:
              type: [string, 'null']
              description: Where the mean-flow prior comes from, in words.
        reasons:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [code, message]
            properties:
              code:
                type: string
                enum:
                  - wave_speed_identified
                  - paper_identified
                  - segment_too_short
                  - wave_speed_not_identified
                  - wave_speed_from_prior
                  - paper_not_identified
                  - mean_flow_is_prior
                  - temporal_window_assumed
              message: {type: string}
    FlowExtreme:
      type: object
      additionalProperties: false
      required: [flow_cm3_s, pulsatile_cm3_s, t_s, band_cm3_s]
      properties:
        flow_cm3_s:
          type: number
          description: The flow, cm³/s - the prior mean flow plus the measured pulsatile part.
        pulsatile_cm3_s:
          type: number
          description: flow_cm3_s less the mean flow - the part the data measure.
        t_s:
          type: number
          description: When in the cycle, s after the R wave.
        band_cm3_s:
          description: >-
            The extreme of the band's lower and of its upper edge (5-95 %, of the pulsatile part,
            on the prior mean); null without bootstrap draws.
          oneOf:
            - type: array
              minItems: 2
              maxItems: 2
              items: {type: number}
            - type: 'null'
    RobustFlow:
      type: object
      additionalProperties: false
      required:
        - position_cm
        - mean_flow_cm3_s
        - peak
        - minimum
        - backward_flow_fraction
        - backward_flow_fraction_band
        - inlet_reynolds
        - reynolds
        - womersley
      properties:
        position_cm:
          type: number
          description: Where the peak, minimum and fraction are read - the segment's start, cm.
        mean_flow_cm3_s:
          type: number
          description: The mean flow they sit on, cm³/s - the prior (robust.mean_flow_source).
        peak:
          $ref: '#/components/schemas/FlowExtreme'
        minimum:
          $ref: '#/components/schemas/FlowExtreme'
        backward_flow_fraction:
          type: number
          minimum: 0
          maximum: 1
          description: Backward over forward volume in one cycle; it rests on the prior mean flow too.
        backward_flow_fraction_band:
          description: The fraction at the band's upper and lower edge; null without bootstrap draws.
          oneOf:
            - type: array
              minItems: 2
              maxItems: 2
              items: {type: number}
            - type: 'null'
        inlet_reynolds:
          type: array
          description: Re(t) = 2 rho q / (eta sqrt(pi S)) at the inlet on robust.curves.t_s (S the time-mean area there).
          items: {type: number}
        reynolds:
          $ref: '#/components/schemas/Reynolds'
        womersley:
          $ref: '#/components/schemas/Womersley'
    VerdictFigure:
      type: object
      additionalProperties: false
      required: [value, ci90, basis]
      properties:
        value: {type: number}
        ci90:
          description: The 90 % interval where the method gives one (an end null when open).
          oneOf:
            - type: array
              minItems: 2
              maxItems: 2
              items: {type: [number, 'null']}
            - type: 'null'
        basis:
          type: string
          enum: [measured, prior, measured_on_prior]
          description: >-
            `prior`: set by the priors (the mean flow always is), not measured.
            `measured_on_prior`: the pulsatile part measured, on the mean flow of the prior (a
            peak or minimum flow, the backward-flow fraction).
    Reconstruction:
      type: object
      description: >-
        The engine's result. "No answer" from the mathematics is not an error: `status` and
        `reason` say why, and the numbers are null.
      required:
        - status
        - reason
        - alpha_min
        - alpha_max
        - alpha_opt
        - mse
        - mean_flow
        - kotin
        - wave_speed_cm_s
        - heart_rate_bpm
        - period_s
        - segment_length_cm
        - curves
        - curves_withheld
        - reynolds
        - womersley
        - feasible_set
        - alpha_search_range
        - scan
        - consistency_profile
        - diagnostics
        - warnings
        - robust
        - temporal_window_s
        - temporal_window_source
        - verdict
        - options
      properties:
        status:
          $ref: '#/components/schemas/Status'
        temporal_window_s:
          type: number
          minimum: 0
          description: >-
            The scanner's temporal window both methods corrected for, s (full width at half
            maximum; 0 = instantaneous phases).
        temporal_window_source:
          $ref: '#/components/schemas/WindowSource'
        areas:
          $ref: '#/components/schemas/AreaTable'
          description: Study analyses only - the area table the segmentation measured (x = 0 at the segment's start).
        segmentation:
          $ref: '#/components/schemas/Segmentation'
        plan:
          description: >-
            Study analyses only - what the study's protocol could give for the segment measured
            (as `GET /v1/studies/{study_uid}/plan`, with the measured length), to read beside what
            it gave; or why there is none.
          oneOf:
            - $ref: '#/components/schemas/StudyPlan'
            - $ref: '#/components/schemas/StudyPlanUnavailable'
        reason:
          type: [string, 'null']
          description: Why there is no answer, when status is not `ok`; null otherwise.
        alpha_min:
          type: [number, 'null']
          description: >-
            Lower end of alpha_opt's piece of the feasible set, cm³/s², when it is set by a
            mean-flow bound; null otherwise (admissibility or the search range bounds it, or no optimum).
        alpha_max:
          type: [number, 'null']
          description: >-
            Upper end of alpha_opt's piece of the feasible set, cm³/s², when it is set by a
            mean-flow bound; null otherwise.
        alpha_opt:
          type: [number, 'null']
          description: The alpha that minimises the consistency functional I over the feasible set, cm³/s².
        mse:
          type: [number, 'null']
          description: >-
            sqrt(I(alpha_opt) / T): the RMS mismatch of the two blocks' flows at their common
            section, cm³/s.
        mean_flow:
          type: [number, 'null']
          description: Mean flow of the whole segment over the cycle at alpha_opt, cm³/s.
        kotin:
          type: [boolean, 'null']
          description: Whether Kotin's condition -A·C > 0 holds for all t on the whole segment at alpha_opt.
        wave_speed_cm_s:
          type: [number, 'null']
          description: Pulse-wave velocity implied by alpha_opt, c = sqrt(alpha / sqrt(mean S)), cm/s.
        heart_rate_bpm:
          type: number
          description: Heart rate, beats per minute.
        period_s:
          type: number
          description: Cardiac period T, s.
        segment_length_cm:
          type: number
          description: Length of the segment, cm.
        curves:
          description: >-
            The flow curves; null unless status is `ok` and the data identify alpha
            (diagnostics.identified): otherwise they are withheld and `curves_withheld` says why.
          oneOf:
            - $ref: '#/components/schemas/Curves'
            - type: 'null'
        curves_withheld:
          type: [string, 'null']
          description: Why an answer's flow curves are withheld; null otherwise.
        reynolds:
          description: Reynolds numbers; null unless `curves` are given.
          oneOf:
            - $ref: '#/components/schemas/Reynolds'
            - type: 'null'
        womersley:
          $ref: '#/components/schemas/Womersley'
        feasible_set:
          type: array
          description: The intervals of alpha where both blocks are admissible and the mean flow is within the bounds.
          items:
            $ref: '#/components/schemas/Piece'
        alpha_search_range:
          type: array
          description: The alpha search range [min, max], cm³/s².
          minItems: 2
          maxItems: 2
          items:
            type: number
        scan:
          $ref: '#/components/schemas/Scan'
        consistency_profile:
          oneOf:
            - $ref: '#/components/schemas/ConsistencyProfile'
            - type: 'null'
          description: >-
            I(alpha) and qbar(alpha) on 41 log-spaced alphas across the feasible piece that
            holds alpha_opt; null when there is no optimum.
        diagnostics:
          $ref: '#/components/schemas/Diagnostics'
        warnings:
          type: array
          description: >-
            Plain-language caveats: alpha not identified, optimum on an edge, a flat I, a poor
            fit, a near-sonic solution, an implausible wave speed, no answer.
          items:
            type: string
        robust:
          description: The robust estimator's answer; null when options.method is `paper`.
          oneOf:
            - $ref: '#/components/schemas/Robust'
            - type: 'null'
        robust_flow:
          description: >-
            What a clinician reads off the robust flow (peak, minimum, backward-flow fraction,
            Reynolds and Womersley numbers); null without robust curves.
          oneOf:
            - $ref: '#/components/schemas/RobustFlow'
            - type: 'null'
        verdict:
          description: >-
            One answer over both methods (null only in results stored before verdicts
            existed): whether the data measured the flow, whose numbers are the headline,
            and why.
          oneOf:
            - $ref: '#/components/schemas/Verdict'
            - type: 'null'
        options:
          description: The options used, every default filled in.
          allOf:
            - $ref: '#/components/schemas/AnalysisOptions'
          required:
            - block_length_cm
            - mean_flow_min_cm3_s
            - mean_flow_max_cm3_s
            - harmonics
            - blood_density_g_cm3
            - blood_viscosity_poise
            - report_fractions
            - alpha_search_min
            - alpha_search_max
            - scan_points_per_decade
            - curve_points
            - method
            - cardiac_output_l_min
            - wave_speed_min_cm_s
            - wave_speed_max_cm_s
            - wave_speed_prior
            - wave_speed_model_error
            - bootstrap_draws
            - bootstrap_seed
            - temporal_window_s
