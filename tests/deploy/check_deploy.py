#!/usr/bin/python3
"""Static checks of deploy/: the Dockerfile, the compose file and the Kubernetes manifests.

No Docker engine or cluster runs where the tests run, so this checks what can be checked
without one: every YAML parses, the fields that carry the security and availability
properties are there and consistent with each other (labels, ports, volumes, secrets), the
Dockerfile's stages use deploy/install.sh, run as non-root, health-check through
`haustra health` and never copy keys or certificates in.

Usage: check_deploy.py DEPLOY_DIR [unittest args, e.g. DockerfileTest]
Needs /usr/bin/python3 with python3-yaml (deploy/install.sh installs it).
"""

import copy
import glob
import os
import re
import shlex
import sys
import unittest

import yaml

DEPLOY_DIR = None  # set from argv in main()

POD_LABELS = {"app.kubernetes.io/name": "haustra", "app.kubernetes.io/component": "server"}
KNOWN_API = {
    "Deployment": "apps/v1",
    "Service": "v1",
    "Secret": "v1",
    "PodDisruptionBudget": "policy/v1",
    "Kustomization": "kustomize.config.k8s.io/v1beta1",
}


def read(path):
    with open(path, encoding="utf-8") as f:
        return f.read()


def load_all(path):
    with open(path, encoding="utf-8") as f:
        return [d for d in yaml.safe_load_all(f) if d is not None]


def parse_dockerfile(text):
    """Returns stages: [{'from': str, 'name': str|None, 'instructions': [(KEYWORD, args)]}]."""
    logical, current = [], ""
    for raw in text.splitlines():
        stripped = raw.strip()
        if not current and (not stripped or stripped.startswith("#")):
            continue
        if current and stripped.startswith("#"):
            continue  # comment lines inside a continuation are dropped by Docker
        if stripped.endswith("\\"):
            current += stripped[:-1] + " "
            continue
        current += stripped
        logical.append(current)
        current = ""
    if current:
        logical.append(current)
    stages = []
    for line in logical:
        keyword, _, args = line.partition(" ")
        keyword = keyword.upper()
        if keyword == "FROM":
            m = re.match(r"(?:--platform=\S+\s+)?(\S+)(?:\s+AS\s+(\S+))?\s*$", args.strip(), re.I)
            if not m:
                raise ValueError("bad FROM: " + line)
            stages.append({"from": m.group(1), "name": m.group(2), "instructions": []})
        elif keyword == "ARG" and not stages:
            continue
        else:
            if not stages:
                raise ValueError("instruction before FROM: " + line)
            stages[-1]["instructions"].append((keyword, args.strip()))
    return stages


def exec_form(args):
    """["a", "b"] -> [a, b]; shell form -> shlex split."""
    args = args.strip()
    if args.startswith("["):
        return yaml.safe_load(args)
    return shlex.split(args)


class DockerfileTest(unittest.TestCase):
    def setUp(self):
        self.path = os.path.join(DEPLOY_DIR, "Dockerfile")
        self.stages = parse_dockerfile(read(self.path))

    def runs(self, stage):
        return [a for k, a in stage["instructions"] if k == "RUN"]

    def test_two_debian12_stages_build_then_runtime(self):
        self.assertGreaterEqual(len(self.stages), 2)
        build, runtime = self.stages[0], self.stages[-1]
        self.assertEqual(build["name"], "build")
        self.assertRegex(build["from"], r"^debian:12(\b|-)")
        self.assertRegex(runtime["from"], r"^debian:12(\b|-)")
        self.assertNotEqual(runtime["name"], "build")

    def test_build_stage_uses_the_install_and_build_scripts(self):
        runs = " ".join(self.runs(self.stages[0]))
        self.assertRegex(runs, r"deploy/install\.sh(?!\s+--runtime)")
        self.assertIn("deploy/build.sh", runs)

    def test_runtime_stage_installs_runtime_libraries_only(self):
        runtime = self.stages[-1]
        runs = " ".join(self.runs(runtime))
        self.assertRegex(runs, r"install\.sh\s+--runtime")
        self.assertNotRegex(runs, r"apt-get\s+install", "packages come from install.sh --runtime")
        self.assertNotRegex(runs, r"build-essential|-dev\b")
        copies = [a for k, a in runtime["instructions"] if k in ("COPY", "ADD")]
        for args in copies:
            if "--from=build" in args:
                self.assertRegex(args, r"haustra")
            else:
                self.assertIn("install.sh", args, "runtime stage copies only install.sh and binaries")

    def test_runtime_runs_as_a_non_root_user(self):
        instructions = self.stages[-1]["instructions"]
        users = [a for k, a in instructions if k == "USER"]
        self.assertTrue(users, "runtime stage must set USER")
        user = users[-1].split(":")[0]
        self.assertNotIn(user, ("root", "0"))
        runs = " ".join(a for k, a in instructions if k == "RUN")
        if user.isdigit():
            self.assertRegex(runs, r"useradd[^&]*--uid\s+%s\b" % user)
        keywords = [k for k, _ in instructions]
        self.assertLess(len(keywords) - 1 - keywords[::-1].index("USER"), keywords.index("ENTRYPOINT"),
                        "USER comes before ENTRYPOINT")

    def test_healthcheck_uses_haustra_health(self):
        checks = [a for k, a in self.stages[-1]["instructions"] if k == "HEALTHCHECK"]
        self.assertEqual(len(checks), 1)
        _, _, command = checks[0].partition("CMD")
        argv = exec_form(command)
        self.assertEqual(argv[:2], ["haustra", "health"])
        self.assertIn("127.0.0.1:50051", argv)

    def test_entrypoint_is_the_server(self):
        entry = [a for k, a in self.stages[-1]["instructions"] if k == "ENTRYPOINT"]
        self.assertEqual(exec_form(entry[-1])[0], "haustra-server")
        self.assertIn("50051", " ".join(a for k, a in self.stages[-1]["instructions"] if k == "EXPOSE"))

    def test_no_certificates_keys_or_tokens_baked_in(self):
        secretish = re.compile(r"\.(key|pem|crt|p12|pfx)\b|/tls\b|tokens?\b", re.I)
        for stage in self.stages:
            for keyword, args in stage["instructions"]:
                if keyword in ("COPY", "ADD"):
                    sources = [s for s in exec_form(args) if not s.startswith("--")][:-1]
                    for source in sources:
                        self.assertNotRegex(source, secretish, "%s %s" % (keyword, args))
                if keyword in ("ENV", "ARG"):
                    self.assertNotRegex(args, r"HAUSTRA_TOKEN\s*=|PRIVATE KEY", args)
        # `COPY . .` sends the context: the context filter must exclude key material.
        ignore = read(self.path + ".dockerignore").split()
        for pattern in ("**/*.key", "**/*.pem", "**/*.crt"):
            self.assertIn(pattern, ignore)

    def test_configuration_by_environment_with_mounted_certificates(self):
        env = " ".join(a for k, a in self.stages[-1]["instructions"] if k == "ENV")
        self.assertRegex(env, r"HAUSTRA_SERVER_TLS_CERT=/etc/haustra/tls/")
        self.assertRegex(env, r"HAUSTRA_SERVER_TLS_KEY=/etc/haustra/tls/")
        self.assertRegex(env, r"HAUSTRA_LISTEN=")
        self.assertNotRegex(env, r"ALLOW_INSECURE_REMOTE=1", "plain text is never the image default")


def env_map(container):
    return {e["name"]: e.get("value") for e in container.get("env", [])}


def apply_json_patch(document, operations):
    """The subset of RFC 6902 the manifests use: replace, remove, add."""
    document = copy.deepcopy(document)
    for op in operations:
        parts = [p.replace("~1", "/").replace("~0", "~") for p in op["path"].split("/")[1:]]
        parent = document
        for part in parts[:-1]:
            parent = parent[int(part)] if isinstance(parent, list) else parent[part]
        last = parts[-1]
        key = int(last) if isinstance(parent, list) and last != "-" else last
        if op["op"] == "remove":
            del parent[key]
        elif op["op"] == "replace":
            if isinstance(parent, dict):
                assert key in parent, "replace of a missing path " + op["path"]
            parent[key] = op["value"]
        elif op["op"] == "add":
            if isinstance(parent, list):
                parent.insert(len(parent) if key == "-" else key, op["value"])
            else:
                parent[key] = op["value"]
        else:
            raise ValueError("unsupported op " + op["op"])
    return document


class KubernetesTest(unittest.TestCase):
    def setUp(self):
        self.dir = os.path.join(DEPLOY_DIR, "k8s")
        self.docs = {}
        for path in sorted(glob.glob(os.path.join(self.dir, "**", "*.yaml"), recursive=True)):
            self.docs[os.path.relpath(path, self.dir)] = load_all(path)
        self.by_kind = {}
        for name, docs in self.docs.items():
            if name.startswith("mesh/") or name == "secrets.example.yaml":
                continue
            for d in docs:
                if isinstance(d, dict) and "kind" in d:
                    self.by_kind.setdefault(d["kind"], []).append(d)
        self.deployment = self.by_kind["Deployment"][0]
        self.pod = self.deployment["spec"]["template"]["spec"]
        self.container = self.pod["containers"][0]

    def test_every_manifest_parses_and_has_kind_api_and_name(self):
        self.assertIn("deployment.yaml", self.docs)
        for name, docs in self.docs.items():
            if name == "mesh/deployment-patch.yaml":
                self.assertIsInstance(docs[0], list)  # a JSON patch
                continue
            for d in docs:
                self.assertIn(d.get("kind"), KNOWN_API, name)
                self.assertEqual(d.get("apiVersion"), KNOWN_API[d["kind"]], name)
                if d["kind"] != "Kustomization":
                    self.assertTrue(d["metadata"]["name"], name)

    def test_selector_matches_pod_labels(self):
        self.assertEqual(self.deployment["spec"]["selector"]["matchLabels"], POD_LABELS)
        labels = self.deployment["spec"]["template"]["metadata"]["labels"]
        for k, v in POD_LABELS.items():
            self.assertEqual(labels.get(k), v)

    def test_probes_ask_grpc_health(self):
        for probe_name in ("readinessProbe", "livenessProbe"):
            probe = self.container[probe_name]
            if "grpc" in probe:
                self.assertEqual(probe["grpc"]["port"], 50051)
            else:
                argv = probe["exec"]["command"]
                self.assertEqual(argv[:2], ["haustra", "health"], probe_name)
                self.assertIn("127.0.0.1:50051", argv)
            self.assertGreater(probe["periodSeconds"], 0)
            self.assertGreaterEqual(probe["timeoutSeconds"], 1)

    def test_probe_tls_settings_match_the_servers(self):
        env = env_map(self.container)
        if env.get("HAUSTRA_SERVER_TLS_CERT"):
            self.assertTrue(env.get("HAUSTRA_TLS_CA"), "a TLS server needs a TLS health probe")
            self.assertTrue(env.get("HAUSTRA_TLS_SERVER_NAME"))
            # $(VAR) references must name variables defined before them.
            names = [e["name"] for e in self.container["env"]]
            for ref in re.findall(r"\$\((\w+)\)", env["HAUSTRA_TLS_SERVER_NAME"]):
                self.assertLess(names.index(ref), names.index("HAUSTRA_TLS_SERVER_NAME"))
        self.assertNotIn("HAUSTRA_ALLOW_INSECURE_REMOTE", env)
        self.assertNotIn("HAUSTRA_TOKEN", env, "no token in the manifest")

    def test_runs_as_non_root_with_a_locked_down_container(self):
        pod_sc = self.pod["securityContext"]
        self.assertIs(pod_sc["runAsNonRoot"], True)
        self.assertNotEqual(pod_sc.get("runAsUser", 0), 0)
        sc = self.container["securityContext"]
        self.assertIs(sc["allowPrivilegeEscalation"], False)
        self.assertIs(sc["readOnlyRootFilesystem"], True)
        self.assertIn("ALL", sc["capabilities"]["drop"])
        self.assertIs(self.pod.get("automountServiceAccountToken"), False)

    def test_resources_are_requested(self):
        resources = self.container["resources"]
        cpu = str(resources["requests"]["cpu"])
        memory = str(resources["requests"]["memory"])
        self.assertRegex(cpu, r"^\d+(\.\d+)?m?$")
        self.assertRegex(memory, r"^\d+(Ki|Mi|Gi)$")
        self.assertIn("memory", resources["limits"])

    def test_certificates_come_from_a_secret_volume_mounted_read_only(self):
        volumes = {v["name"]: v for v in self.pod["volumes"]}
        mounts = {m["name"]: m for m in self.container["volumeMounts"]}
        self.assertEqual(set(mounts), set(volumes), "every volume mounted, every mount backed")
        tls = [n for n, v in volumes.items() if v.get("secret", {}).get("secretName") == "haustra-tls"]
        self.assertEqual(len(tls), 1)
        mount = mounts[tls[0]]
        self.assertIs(mount.get("readOnly"), True)
        env = env_map(self.container)
        for var in ("HAUSTRA_SERVER_TLS_CERT", "HAUSTRA_SERVER_TLS_KEY", "HAUSTRA_TLS_CLIENT_CA"):
            if env.get(var):
                self.assertTrue(env[var].startswith(mount["mountPath"] + "/"), var)
                item_paths = [i["path"] for i in volumes[tls[0]]["secret"].get("items", [])]
                if item_paths:
                    self.assertIn(os.path.basename(env[var]), item_paths, var)
        mode = volumes[tls[0]]["secret"].get("defaultMode", 0o644)
        self.assertEqual(mode & 0o007, 0, "keys not world-readable")
        self.assertEqual(self.pod["securityContext"].get("fsGroup"), self.pod["securityContext"]["runAsUser"])

    def test_graceful_shutdown_fits_the_grace_period(self):
        self.assertGreater(self.pod["terminationGracePeriodSeconds"], 30)

    def test_services_select_the_pods_and_target_the_grpc_port(self):
        port_names = {p["name"]: p["containerPort"] for p in self.container["ports"]}
        services = self.by_kind["Service"]
        self.assertTrue(any(s["spec"].get("clusterIP") == "None" for s in services),
                        "a headless Service lets a session-aware proxy see every replica")
        for service in services:
            for k, v in service["spec"]["selector"].items():
                self.assertEqual(POD_LABELS.get(k), v)
            for port in service["spec"]["ports"]:
                target = port["targetPort"]
                self.assertIn(target if isinstance(target, int) else port_names.get(target),
                              port_names.values())
                self.assertEqual(port.get("appProtocol"), "grpc")

    def test_disruption_budget_selects_the_pods(self):
        pdb = self.by_kind["PodDisruptionBudget"][0]
        self.assertEqual(pdb["spec"]["selector"]["matchLabels"], POD_LABELS)

    def test_kustomization_lists_existing_files_and_no_example_secret(self):
        for name in ("kustomization.yaml", "mesh/kustomization.yaml"):
            kustomization = self.docs[name][0]
            base = os.path.dirname(os.path.join(self.dir, name))
            for resource in kustomization["resources"]:
                self.assertTrue(os.path.exists(os.path.join(base, resource)), resource)
                self.assertNotIn("secret", resource)
            for patch in kustomization.get("patches", []):
                self.assertTrue(os.path.exists(os.path.join(base, patch["path"])))

    def test_mesh_variant_uses_native_grpc_probes_and_says_plain_text(self):
        patch = self.docs["mesh/deployment-patch.yaml"][0]
        patched = apply_json_patch(self.deployment, patch)
        pod = patched["spec"]["template"]["spec"]
        container = pod["containers"][0]
        for probe_name in ("readinessProbe", "livenessProbe"):
            self.assertEqual(container[probe_name]["grpc"]["port"], 50051)
        env = env_map(container)
        self.assertEqual(env.get("HAUSTRA_ALLOW_INSECURE_REMOTE"), "1")
        self.assertFalse(env.get("HAUSTRA_SERVER_TLS_CERT"))
        self.assertTrue(env.get("HAUSTRA_TOKENS_FILE"), "identity still required")
        volumes = {v["name"] for v in pod["volumes"]}
        mounts = {m["name"] for m in container["volumeMounts"]}
        self.assertEqual(volumes, mounts)
        self.assertNotIn("tls", volumes)

    def test_no_private_key_material_in_manifests(self):
        for path in glob.glob(os.path.join(self.dir, "**", "*.yaml"), recursive=True):
            self.assertNotRegex(read(path), r"-----BEGIN [A-Z ]*PRIVATE KEY-----", path)


class ComposeTest(unittest.TestCase):
    def setUp(self):
        self.compose = load_all(os.path.join(DEPLOY_DIR, "compose.yaml"))[0]
        self.services = self.compose["services"]

    def test_server_and_replay_job(self):
        self.assertEqual(set(self.services), {"server", "replay"})
        replay = self.services["replay"]
        self.assertEqual(replay["depends_on"]["server"]["condition"], "service_healthy")
        command = " ".join(replay["command"]) if isinstance(replay["command"], list) else replay["command"]
        self.assertRegex(command, r"haustra replay \S+ --server server:50051")

    def test_builds_with_the_deploy_dockerfile(self):
        build = self.services["server"]["build"]
        context = os.path.normpath(os.path.join(DEPLOY_DIR, build["context"]))
        self.assertTrue(os.path.isfile(os.path.join(context, build["dockerfile"])))
        self.assertEqual(self.services["replay"]["image"], self.services["server"]["image"])

    def test_server_uses_tls_and_mounts_certificates_read_only(self):
        server = self.services["server"]
        env = server["environment"]
        self.assertTrue(env["HAUSTRA_SERVER_TLS_CERT"])
        self.assertNotIn("HAUSTRA_ALLOW_INSECURE_REMOTE", env)
        mounts = {v.split(":")[1]: v for v in server["volumes"]}
        self.assertTrue(mounts["/etc/haustra/tls"].endswith(":ro"))
        for var in ("HAUSTRA_SERVER_TLS_CERT", "HAUSTRA_SERVER_TLS_KEY", "HAUSTRA_TLS_CLIENT_CA",
                    "HAUSTRA_TOKENS_FILE"):
            directory = os.path.dirname(env[var])
            self.assertIn(directory, mounts, var)
            self.assertTrue(mounts[directory].endswith(":ro"), var)
        for port in server.get("ports", []):
            self.assertTrue(str(port).startswith("127.0.0.1:"), "published on loopback only: %s" % port)

    def test_replay_client_trusts_the_ca_and_never_gets_server_keys(self):
        replay = self.services["replay"]
        env = replay["environment"]
        self.assertTrue(env["HAUSTRA_TLS_CA"])
        self.assertNotIn("HAUSTRA_TOKEN", env, "a token, if any, comes from a mounted file")
        for volume in replay["volumes"]:
            self.assertNotIn("server", volume.split(":")[0])
            self.assertTrue(volume.endswith(":ro"))

    def test_hardening(self):
        for name, service in self.services.items():
            self.assertIs(service.get("read_only"), True, name)
            self.assertIn("ALL", service.get("cap_drop", []), name)
            self.assertNotIn(str(service.get("user", "")).split(":")[0], ("root", "0"), name)


def main():
    global DEPLOY_DIR
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    DEPLOY_DIR = os.path.abspath(sys.argv[1])
    unittest.main(argv=[sys.argv[0]] + sys.argv[2:], verbosity=2)


if __name__ == "__main__":
    main()
