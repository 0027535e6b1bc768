# Lower bound for the +3 kN step at 0.9 s on vd1 (30 mm/s stage): the most aggressive
# possible reaction (u = u_max from the instant of the step) until the velocity is back at its
# reference. Any causal controller's velocity error during this dip is at least as large, since
# u_max maximises the pump flow at every instant (x1 is monotone in u; p and v respond
# monotonically to flow).
Kv,Td,be,Vg,A1,Dp,Ct,Bp,K,mt,FL=100,0.005,1.6e9,3.9e-3,3.1e-3,6e-6,2.07e-13,3e3,0,50,9.3e3
def f(x,u,fl):
    x1,x2,x3,x4=x
    V=Vg+A1*x3
    return [(Kv*u-x1)/Td, be/V*(Dp*x1*(1-x2/be)-Ct*x2-A1*x4), x4, (A1*x2-Bp*x4-K*x3-fl)/mt]
def rk4(x,u,fl,h):
    k1=f(x,u,fl); k2=f([a+h/2*b for a,b in zip(x,k1)],u,fl); k3=f([a+h/2*b for a,b in zip(x,k2)],u,fl); k4=f([a+h*b for a,b in zip(x,k3)],u,fl)
    return [a+h/6*(b+2*c+2*d+e) for a,b,c,d,e in zip(x,k1,k2,k3,k4)]
v=0.03; y=0.04  # steady 30 mm/s
x2=(Bp*v+FL)/A1; V=Vg+A1*y; x1=(Ct*x2+A1*v)/(Dp*(1-x2/be)); x=[x1,x2,y,v]
h=1e-6; t=0; ie2=0; vmin=v
while True:
    x=rk4(x,3.14,FL+3000,h); t+=h
    e=x[3]-v; ie2+=e*e*h; vmin=min(vmin,x[3])
    if x[3]>=v or t>0.05: break
print(f"dip lasts {t*1e3:.2f} ms, v_min = {vmin*1e3:.1f} mm/s, int e^2 = {ie2:.3e} m^2/s")
print(f"RMSE over vd1 (1.82 s) from the dip alone >= {(ie2/1.8207)**0.5*1e3:.2f} mm/s")
