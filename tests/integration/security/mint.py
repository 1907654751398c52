# Keys and tokens for the JWT tests, made with PyJWT and cryptography (an
# independent implementation): a JWKS with an RSA, an EC P-256 and an
# Ed25519 key, a second JWKS with a rotated RSA key added, and tokens good
# and bad, written as tokens.json.
import base64, hashlib, hmac, json, sys, time

import jwt
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ec, ed25519, rsa

out = sys.argv[1]
ISS, AUD = "https://idp.hospital.test/realms/ct", "ctaflow"
now = int(time.time())

rsa1 = rsa.generate_private_key(public_exponent=65537, key_size=2048)
rsa2 = rsa.generate_private_key(public_exponent=65537, key_size=2048)
ec1 = ec.generate_private_key(ec.SECP256R1())
ed1 = ed25519.Ed25519PrivateKey.generate()


def jwk(key, kid, alg):
    d = json.loads(jwt.algorithms.get_default_algorithms()[alg].to_jwk(key.public_key()))
    d.update(kid=kid, use="sig", alg=alg)
    return d


first = {"keys": [jwk(rsa1, "r1", "RS256"), jwk(ec1, "e1", "ES256"), jwk(ed1, "d1", "EdDSA")]}
rotated = {"keys": first["keys"] + [jwk(rsa2, "r2", "RS256")]}
json.dump(first, open(f"{out}/jwks.json", "w"))
json.dump(rotated, open(f"{out}/jwks-rotated.json", "w"))


def claims(**over):
    c = {"iss": ISS, "aud": AUD, "sub": "user-0001", "preferred_username": "dr.house",
         "iat": now, "exp": now + 600, "scope": "openid ctaflow.read"}
    c.update(over)
    return {k: v for k, v in c.items() if v is not None}


def b64(b):
    return base64.urlsafe_b64encode(b).rstrip(b"=").decode()


def unsigned(header, body):
    return b64(json.dumps(header).encode()) + "." + b64(json.dumps(body).encode())


pub_pem = rsa1.public_key().public_bytes(serialization.Encoding.PEM,
                                         serialization.PublicFormat.SubjectPublicKeyInfo)
hs_input = unsigned({"alg": "HS256", "typ": "JWT", "kid": "r1"}, claims())
hs_sig = b64(hmac.new(pub_pem, hs_input.encode(), hashlib.sha256).digest())

tokens = {
    "rs256_read": jwt.encode(claims(), rsa1, "RS256", headers={"kid": "r1"}),
    "es256_write": jwt.encode(claims(scope=None, roles=["ctaflow.write"]), ec1, "ES256",
                              headers={"kid": "e1"}),
    "eddsa_admin": jwt.encode(claims(scope="ctaflow.admin ctaflow.read"), ed1, "EdDSA",
                              headers={"kid": "d1"}),
    "no_roles": jwt.encode(claims(scope="openid profile"), rsa1, "RS256", headers={"kid": "r1"}),
    "expired": jwt.encode(claims(exp=now - 3600), rsa1, "RS256", headers={"kid": "r1"}),
    "expired_within_skew": jwt.encode(claims(exp=now - 10), rsa1, "RS256", headers={"kid": "r1"}),
    "future_nbf": jwt.encode(claims(nbf=now + 3600), rsa1, "RS256", headers={"kid": "r1"}),
    "wrong_issuer": jwt.encode(claims(iss="https://evil.test"), rsa1, "RS256", headers={"kid": "r1"}),
    "wrong_audience": jwt.encode(claims(aud="other-app"), rsa1, "RS256", headers={"kid": "r1"}),
    "no_exp": jwt.encode(claims(exp=None), rsa1, "RS256", headers={"kid": "r1"}),
    "wrong_key": jwt.encode(claims(), rsa2, "RS256", headers={"kid": "r1"}),
    "rotated_kid": jwt.encode(claims(sub="user-0002"), rsa2, "RS256", headers={"kid": "r2"}),
    "alg_none": unsigned({"alg": "none", "typ": "JWT"}, claims()) + ".",
    "hs256_public_key": hs_input + "." + hs_sig,
}
json.dump(tokens, open(f"{out}/tokens.json", "w"))
